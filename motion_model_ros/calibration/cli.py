"""
``motion_model_calibrate``: fit the motion models' alphas to a recording with a reference.

Reads odometry (``nav_msgs/Odometry``: poses for the odometry model, twists as measured
velocities), velocity commands (``geometry_msgs/Twist`` or ``TwistStamped``) and reference poses
(``geometry_msgs/PoseStamped`` or ``PoseWithCovarianceStamped`` from motion capture,
``nav_msgs/Odometry`` from SLAM or a simulator's ground truth, ``geometry_msgs/TransformStamped``)
from a rosbag2 (sqlite3 or mcap, read with ``rosbags``, no ROS installation needed), or the
same streams from a CSV file, or a public log (:mod:`.logs`: a corrected CARMEN log, fitted on
its keyframe intervals; an MRCLAM robot's commands against its Vicon ground truth). Fits the
odometry model's alpha1..alpha4 and the velocity model's alpha1..alpha6 (see
:mod:`motion_model_ros.calibration`), prints a report, and writes a parameter file for the
node, a JSON summary and a calibration plot.
Exit status: 0 on success, 2 on bad input (unreadable file, missing topic or column, too few
usable intervals), with a one-line error on stderr.
"""

import argparse
import json
import math
from pathlib import Path
import sys
from typing import List, Optional, Sequence, TextIO

import numpy as np

from ..cli import run_tool
from ..errors import one_line, ToolError
from ..params import write_parameter_file
from .errors import InputError
from .keyframes import calibrate_keyframes
from .logs import LOG_FORMATS, read_log
from .pipeline import calibrate_odometry, calibrate_velocity, CalibrationResult
from .readers import read_bag, read_csv
from .report import distribution_label, parameter_values, plot_calibration, result_to_dict
from .settings import CalibrationSettings

PROG = 'motion_model_calibrate'


def build_parser() -> argparse.ArgumentParser:
    """Return the command's argument parser."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Fit the motion models' alphas (maximum likelihood) to odometry or "
                    'velocities against reference poses, from a rosbag2 or a CSV file.',
        epilog='CSV columns: t,odom_x,odom_y,odom_yaw,v,omega,ref_x,ref_y,ref_yaw (s, m, rad, '
               'm/s, rad/s; empty cells where a stream has no sample).')
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--bag', help='rosbag2 directory (sqlite3 or mcap)')
    source.add_argument('--csv', help='CSV file (see the epilog for the columns)')
    source.add_argument('--log', help='a public log: a corrected CARMEN log (*.log[.gz], '
                        'odometry model on its keyframe intervals) or an MRCLAM robot '
                        '(RobotN_Odometry.dat or RobotN_Groundtruth.dat, velocity model)')
    parser.add_argument('--format', choices=('auto',) + LOG_FORMATS, default='auto',
                        help='format of --log (default: from its name or first line)')
    parser.add_argument('--odom-topic', default='/odom', help='nav_msgs/Odometry topic')
    parser.add_argument('--reference-topic', default='/ground_truth',
                        help='reference poses: PoseStamped, PoseWithCovarianceStamped, '
                             'Odometry or TransformStamped (default: %(default)s)')
    parser.add_argument('--cmd-topic', default='/cmd_vel', help='Twist or TwistStamped topic')
    parser.add_argument('--model', choices=('odometry', 'velocity', 'omni', 'both'),
                        default='both',
                        help='which model to fit; both: odometry and velocity '
                             '(default: %(default)s)')
    parser.add_argument('--velocity-source', choices=('cmd_vel', 'odom'), default='cmd_vel',
                        help='velocity model input: commands or the odometry twist, as the '
                             "node's velocity_source (default: %(default)s)")
    parser.add_argument('--distribution', choices=('normal', 'triangular', 'both'),
                        default='both', help='noise distribution(s) to fit')
    parser.add_argument('--yaml-distribution', choices=('normal', 'triangular', 'best'),
                        default='normal', help="whose alphas go into the YAML: the normal "
                        "fit's (whose pose-space stage then writes normal or student_t noise, "
                        'the better by held-out likelihood), the triangular, or the better')
    gates = parser.add_argument_group("the node's settings (intervals are cut like the node)")
    gates.add_argument('--update-min-d', type=float, default=0.25, help='m')
    gates.add_argument('--update-min-a', type=float, default=0.2, help='rad')
    gates.add_argument('--min-translation', type=float, default=0.01, help='m')
    gates.add_argument('--no-fold-reverse', action='store_true')
    gates.add_argument('--update-rate', type=float, default=10.0, help='Hz (velocity model)')
    gates.add_argument('--cmd-vel-timeout', default='auto',
                       help="s, or auto (the default): the node's 0.5 s unless the robot holds "
                            'its commands across longer gaps of the command stream (then '
                            'derived, printed and written for the node)')
    data = parser.add_argument_group('alignment and robustness')
    data.add_argument('--max-reference-gap', type=float, default=None,
                      help='longest reference gap to interpolate across, s (default: 3 median '
                           'sample periods of the reference, at least 0.5 s)')
    data.add_argument('--max-odom-jump-distance', type=float, default=1.0,
                      help="an odometry step longer than this (m) is a reset, as the node's "
                           'odom_jump.max_distance (default: %(default)s)')
    data.add_argument('--max-odom-jump-angle', type=float, default=math.pi / 2,
                      help='an odometry turn larger than this (rad) in one step is a reset, as '
                           "the node's odom_jump.max_angle (default: pi/2)")
    data.add_argument('--time-offset', default='auto',
                      help='s added to the control stamps to query the reference, or "auto" '
                           '(estimate; applied under --reference-correction); default auto')
    data.add_argument('--reference-correction', choices=('auto', 'on', 'off'), default='auto',
                      help="remove the reference's time offset, heading offset and lever arm "
                           '(auto: each when significant; both models)')
    data.add_argument('--robot-correction', choices=('auto', 'on', 'off'), default='auto',
                      help='remove the robot-side errors (odometry translation/rotation scale, '
                           'velocity scales and offsets, the turn slowdown) from the control and '
                           'write them for the node (auto: each when significant)')
    data.add_argument('--correct-scale', action='store_true',
                      help='the same as --robot-correction on')
    data.add_argument('--fit-space', choices=('pose', 'noise'), default='pose',
                      help='pose: refit the alphas with the reference noise on every interval '
                           '(normal noise; these alphas are written); noise: the noise-space '
                           'fit only')
    data.add_argument('--rotation-center', choices=('auto', 'off'), default='off',
                      help="odometry model: auto fits odometry.rotation_center_offset (the "
                           'heading error turns about a point ahead, turning in place spreads '
                           'sideways) and writes it if it predicts better held out; off (the '
                           "default): the book's form")
    data.add_argument('--no-robust', action='store_true', help='no outlier component')
    data.add_argument('--max-outlier-fraction', type=float, default=0.05)
    data.add_argument('--ill-conditioned', choices=('drop', 'floor'), default='drop')
    data.add_argument('--reference-jitter', type=float, default=None,
                      help='reference position noise, m (default: estimated)')
    data.add_argument('--folds', type=int, default=5, help='held-out folds')
    data.add_argument('--seed', type=int, default=0)
    out = parser.add_argument_group('output')
    out.add_argument('-o', '--output', help='parameter YAML for the node (--params-file)')
    out.add_argument('--write-settings', action='store_true',
                     help='also write the interval settings as parameters')
    out.add_argument('--plot', help='calibration plot (PNG, needs matplotlib)')
    out.add_argument('--json', help='machine-readable summary')
    return parser


def _seconds_or_auto(value: str, flag: str) -> Optional[float]:
    """Return ``value`` in seconds, or None for ``auto`` (derived from the data)."""
    if value == 'auto':
        return None
    try:
        return float(value)
    except ValueError:
        raise InputError(f'{flag} must be a number of seconds or "auto", got '
                         f'{value!r}') from None


def _settings(args: argparse.Namespace, distribution: str) -> CalibrationSettings:
    time_offset = _seconds_or_auto(args.time_offset, '--time-offset')
    timeout = _seconds_or_auto(args.cmd_vel_timeout, '--cmd-vel-timeout')
    return CalibrationSettings(
        distribution=distribution, update_min_d=args.update_min_d,
        update_min_a=args.update_min_a, min_translation=args.min_translation,
        fold_reverse=not args.no_fold_reverse, update_rate=args.update_rate,
        cmd_vel_timeout=timeout, max_reference_gap=args.max_reference_gap,
        max_odom_jump_distance=args.max_odom_jump_distance,
        max_odom_jump_angle=args.max_odom_jump_angle,
        time_offset=time_offset, reference_correction=args.reference_correction,
        correct_scale=args.correct_scale, robot_correction=args.robot_correction,
        fit_space=args.fit_space, rotation_center=args.rotation_center,
        robust=not args.no_robust,
        max_outlier_fraction=args.max_outlier_fraction, ill_conditioned=args.ill_conditioned,
        reference_jitter=args.reference_jitter, folds=args.folds, seed=args.seed).validate()


def run(args: argparse.Namespace, out: Optional[TextIO] = None) -> int:
    """Run the calibration for parsed arguments; return the exit status."""
    out = sys.stdout if out is None else out
    _settings(args, 'normal')  # a bad flag is refused before any data is read
    models = ['odometry', 'velocity'] if args.model == 'both' else [args.model]
    need_cmd = 'velocity' in models and args.velocity_source == 'cmd_vel'
    if args.bag:
        streams = read_bag(args.bag, args.odom_topic, args.reference_topic,
                           args.cmd_topic if need_cmd else None,
                           need_odom=bool({'odometry', 'omni'} & set(models))
                           or args.velocity_source == 'odom',
                           need_cmd=need_cmd)
        source = (f'bag {args.bag}: odometry {args.odom_topic}, reference '
                  f'{args.reference_topic}'
                  + (f', commands {args.cmd_topic}' if need_cmd else ''))
    elif args.log:
        streams, source = read_log(args.log, args.format, args.model)
    else:
        streams = read_csv(args.csv)
        source = f'CSV {args.csv}'
    velocities = streams.get('twist') if args.velocity_source == 'odom' else streams.get('cmd')
    if (args.csv or args.log) and args.velocity_source == 'odom':
        velocities = streams.get('cmd')  # the CSV's v, omega are whatever was measured
    available = []
    for model in models:
        if 'odom' not in streams and (model == 'omni' or (model == 'odometry'
                                                          and 'keyframes' not in streams)):
            if args.model != 'both':
                raise InputError(f'the {model} model needs odometry poses '
                                 '(--odom-topic / odom_x, odom_y, odom_yaw columns)')
            print('odometry model skipped: no odometry poses', file=out)
            continue
        if model == 'velocity' and velocities is None:
            if args.model != 'both':
                raise InputError('the velocity model needs velocities (--cmd-topic, '
                                 '--velocity-source odom, or v, omega columns)')
            print('velocity model skipped: no velocities', file=out)
            continue
        available.append(model)
    if not available:
        raise InputError('nothing to calibrate: no odometry poses and no velocities')
    distributions = ['normal', 'triangular'] if args.distribution == 'both' \
        else [args.distribution]
    results: List[CalibrationResult] = []
    print(f'data: {source}', file=out)
    for model in available:
        for distribution in distributions:
            settings = _settings(args, distribution)
            if model == 'odometry' and 'keyframes' in streams:
                result = calibrate_keyframes(streams['keyframes'], settings)
            elif model in ('odometry', 'omni'):
                result = calibrate_odometry(streams['odom'], streams['reference'], settings,
                                            model=model)
            else:
                result = calibrate_velocity(velocities, streams['reference'], settings)
            results.append(result)
            print(result.summary(), file=out)
            print(file=out)
    chosen = []
    for model in available:
        candidates = [r for r in results if r.model == model]
        if args.yaml_distribution == 'best':
            pick = max(candidates, key=lambda r: float(np.mean(r.heldout.log_likelihood)))
        else:
            matching = [r for r in candidates if r.fit.distribution == args.yaml_distribution]
            pick = matching[0] if matching else candidates[0]
        chosen.append(pick)
    if args.output:
        values, comments = parameter_values(chosen, model=chosen[0].model,
                                            write_settings=args.write_settings, source=source,
                                            velocity_source=args.velocity_source)
        write_parameter_file(args.output, values, comments=comments, overwrite=True)
        picked = ', '.join(f'{r.model}/{distribution_label(r.distribution)}' for r in chosen)
        print(f'wrote {args.output} ({picked}'
              '; the alphas suit the node with the interval settings above)', file=out)
    if args.json:
        Path(args.json).write_text(json.dumps([result_to_dict(r) for r in results], indent=2,
                                              default=str))
        print(f'wrote {args.json}', file=out)
    if args.plot:
        plot_calibration(results, args.plot)
        print(f'wrote {args.plot}', file=out)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point; returns the exit status (2 on bad input, 130 on Ctrl-C)."""
    args = build_parser().parse_args(argv)

    def body() -> int:
        try:
            return run(args)
        except OSError as exc:  # an output that cannot be written
            raise ToolError(one_line(exc)) from None

    return run_tool(PROG, body, interrupted='interrupted (no output written)')


__all__ = ['build_parser', 'main', 'plot_calibration', 'read_bag', 'read_csv',
           'result_to_dict', 'run']


if __name__ == '__main__':
    sys.exit(main())
