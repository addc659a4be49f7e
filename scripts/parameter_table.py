#!/usr/bin/env python3
"""
Print the node's parameter table (Markdown) from motion_model_ros.params.PARAMETERS.

``--update README.md`` rewrites the table between the ``<!-- parameters -->`` markers, so the
README cannot drift from the code (``test/test_readme.py`` checks that it did not).
"""

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from motion_model_ros.params import PARAMETERS  # noqa: E402

BEGIN = '<!-- parameters -->'
END = '<!-- /parameters -->'


def _number(value) -> str:
    if isinstance(value, float):
        if value == math.pi:
            return 'pi'
        if value == 2.0 * math.pi:
            return '2 pi'
        if value == math.pi / 2.0:
            return 'pi/2'
        return f'{value:g}'
    return str(value)


def table() -> str:
    """Return the parameter table as Markdown."""
    rows = ['| name | type | default | range | meaning (units) |',
            '|---|---|---|---|---|']
    for spec in PARAMETERS:
        if spec.choices:
            legal = ' \\| '.join(spec.choices)
        elif spec.low is not None or spec.high is not None:
            legal = f'[{_number(spec.low)}, {_number(spec.high)}]'
        else:
            legal = 'any'
        kind = spec.kind.__name__ + (', read-only' if spec.read_only else '')
        default = _number(spec.default) if not isinstance(spec.default, str) \
            else f'`{spec.default}`'
        if isinstance(spec.default, bool):
            default = str(spec.default).lower()
        rows.append(f'| `{spec.name}` | {kind} | {default} | {legal} | {spec.description} |')
    return '\n'.join(rows)


def update(path: str) -> bool:
    """Rewrite the table in ``path``; return whether it changed."""
    text = open(path).read()
    start, stop = text.index(BEGIN) + len(BEGIN), text.index(END)
    new = text[:start] + '\n' + table() + '\n' + text[stop:]
    if new != text:
        open(path, 'w').write(new)
    return new != text


def main() -> int:
    """Print or update the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--update', metavar='README')
    args = parser.parse_args()
    if args.update:
        print('updated' if update(args.update) else 'unchanged')
    else:
        print(table())
    return 0


if __name__ == '__main__':
    sys.exit(main())
