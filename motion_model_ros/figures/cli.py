"""``motion_model_figures``: render the figures into a directory (see :mod:`..figures`)."""

import argparse
import sys
from typing import Optional, Sequence

from ..cli import run_tool
from ..errors import one_line, ToolError
from .errors import MissingMatplotlib
from .render import PROG, render_figures
from .scenes import FIGURES


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``motion_model_figures``."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Render the figures of Probabilistic Robotics chapter 5 from '
        "this package's own samplers and densities (PNG files).")
    parser.add_argument('out_dir', metavar='OUT_DIR', help='directory for the PNG files')
    parser.add_argument('--only', nargs='+', metavar='NAME', choices=FIGURES,
                        help=f'render only these figures: {", ".join(FIGURES)}')
    parser.add_argument('--samples', type=int, default=500,
                        help='samples per sample panel and per cloud (default 500, as the book)')
    parser.add_argument('--grid', type=int, default=200,
                        help='cells per axis of the density grids (default 200)')
    parser.add_argument('--bag', metavar='BAG_DIR',
                        help='rosbag2 directory: adds the bag figure, the clouds predicted '
                        'from its nav_msgs/Odometry on /odom or, without /odom, the clouds it '
                        'recorded (geometry_msgs/PoseArray on particlecloud)')
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument('--config-dir', metavar='DIR',
                        help='directory with figure_*.yaml (default: the package config)')
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line; return 0, 1 without matplotlib, 2 on bad input, 130 on Ctrl-C."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.samples < 1:
        parser.error('--samples must be >= 1')
    if args.grid < 2:
        parser.error('--grid must be >= 2')
    if args.only and 'bag' in args.only and args.bag is None:
        parser.error('--only bag needs --bag BAG_DIR')

    def body() -> int:
        try:
            written = render_figures(args.out_dir, args.only, args.samples, args.grid, args.bag,
                                     args.seed, args.config_dir)
        except MissingMatplotlib as error:  # an installation to fix, not bad input: status 1
            print(f'{PROG}: error: {error}', file=sys.stderr)
            return 1
        except OSError as error:  # an output that cannot be written
            raise ToolError(one_line(error)) from None
        for path in written:
            print(path)
        return 0

    return run_tool(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
