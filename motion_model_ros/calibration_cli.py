"""
``motion_model_calibrate``: fit the motion models' alphas to a recording with a reference.

Reads odometry (``nav_msgs/Odometry``: poses for the odometry model, twists as measured
velocities), velocity commands (``geometry_msgs/Twist`` or ``TwistStamped``) and reference poses
(``geometry_msgs/PoseStamped`` or ``PoseWithCovarianceStamped`` from motion capture,
``nav_msgs/Odometry`` from SLAM or a simulator's ground truth, ``geometry_msgs/TransformStamped``)
from a rosbag2 (sqlite3 or mcap, read with ``rosbags``, no ROS installation needed), or the
same streams from a CSV file. Fits the odometry model's alpha1..alpha4 and the velocity
model's alpha1..alpha6 (see :mod:`motion_model_ros.calibration`), prints a report, and writes
a parameter file for the node, a JSON summary and a calibration plot.

CSV format (header row required; ``#`` lines are comments; one clock for all columns)::

    t,odom_x,odom_y,odom_yaw,v,omega,ref_x,ref_y,ref_yaw

``t`` seconds; ``odom_x, odom_y`` m and ``odom_yaw`` rad: the odometry pose (odometry model);
``v`` m/s and ``omega`` rad/s: the command or measured velocity, in force from ``t`` on
(velocity model); ``ref_x, ref_y`` m and ``ref_yaw`` rad: the reference pose. A stream's
columns may be left empty in a row that has no sample of it, so the streams need not share
stamps (the reference is interpolated); columns of a model that is not fitted may be absent.

Exit status: 0 on success, 2 on bad input (unreadable file, missing topic or column, too few
usable intervals), with a one-line error on stderr.
"""

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from .core.angles import yaw_from_quaternion
from .calibration import (CalibrationError, CalibrationResult, CalibrationSettings, KINDS,
                          NAV2_DEFAULT_ALPHA, parameter_yaml, PoseStream, VelocityStream)
from .calibration import calibrate_odometry, calibrate_velocity

POSE_TYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped',
              'geometry_msgs/msg/PoseWithCovarianceStamped', 'geometry_msgs/msg/TransformStamped')
TWIST_TYPES = ('geometry_msgs/msg/Twist', 'geometry_msgs/msg/TwistStamped')
CSV_COLUMNS = ('t', 'odom_x', 'odom_y', 'odom_yaw', 'v', 'omega', 'ref_x', 'ref_y', 'ref_yaw')


class InputError(Exception):
    """Bad input: reported on stderr with exit status 2."""


# --- reading ----------------------------------------------------------------------------------

def _stamp(header, bag_time_ns: int) -> float:
    sec, nanosec = int(header.stamp.sec), int(header.stamp.nanosec)
    if sec == 0 and nanosec == 0:
        return bag_time_ns * 1e-9  # unset header stamp: fall back to the recording time
    return sec + nanosec * 1e-9


def _yaw(q) -> float:
    try:
        return yaw_from_quaternion(q.x, q.y, q.z, q.w)
    except ValueError:
        return math.nan


def _pose_of(message, msgtype: str):
    if msgtype == 'nav_msgs/msg/Odometry':
        pose = message.pose.pose
    elif msgtype == 'geometry_msgs/msg/PoseStamped':
        pose = message.pose
    elif msgtype == 'geometry_msgs/msg/PoseWithCovarianceStamped':
        pose = message.pose.pose
    else:  # TransformStamped
        t = message.transform
        return t.translation.x, t.translation.y, _yaw(t.rotation)
    return pose.position.x, pose.position.y, _yaw(pose.orientation)


def read_bag(path: str, odom_topic: str, reference_topic: str, cmd_topic: Optional[str],
             need_odom: bool, need_cmd: bool) -> Dict[str, object]:
    """
    Read the streams from a rosbag2 directory (or file) with ``rosbags``.

    :return: ``{'odom': PoseStream, 'twist': VelocityStream, 'reference': PoseStream,
        'cmd': VelocityStream}`` (only those found). Stamps: header stamps, or the recording
        time for ``Twist`` (no header) and unset headers.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import get_typestore, Stores
    except ImportError as exc:  # pragma: no cover - rosbags is a dependency of the extra
        raise InputError(f'reading bags needs rosbags ({exc}); or use --csv') from None
    bag = Path(path)
    if not bag.exists():
        raise InputError(f'{path}: no such bag')
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as exc:  # rosbags raises its own hierarchy for unreadable bags
        raise InputError(f'{path}: cannot read the bag: {exc}') from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        roles = [(reference_topic, POSE_TYPES, True),
                 (odom_topic, ('nav_msgs/msg/Odometry',), need_odom)]
        if need_cmd and cmd_topic:
            roles.append((cmd_topic, TWIST_TYPES, True))
        wanted = set()
        for topic, types, required in roles:
            if topic not in topics:
                if not required:
                    continue
                raise InputError(f'{path}: no topic {topic}; the bag has: '
                                 + ', '.join(f'{t} ({m})' for t, m in sorted(topics.items())))
            if topics[topic] not in types:
                raise InputError(f'{path}: {topic} is {topics[topic]}, expected one of '
                                 f'{", ".join(types)}')
            wanted.add(topic)
        data: Dict[str, List] = {'odom': [], 'twist': [], 'reference': [], 'cmd': []}
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, bag_time, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == reference_topic:
                data['reference'].append((_stamp(message.header, bag_time),
                                          *_pose_of(message, connection.msgtype)))
            if connection.topic == odom_topic:
                stamp = _stamp(message.header, bag_time)
                data['odom'].append((stamp, *_pose_of(message, connection.msgtype)))
                twist = message.twist.twist
                data['twist'].append((stamp, twist.linear.x, twist.angular.z))
            if cmd_topic and connection.topic == cmd_topic:
                if connection.msgtype == 'geometry_msgs/msg/TwistStamped':
                    stamp, twist = _stamp(message.header, bag_time), message.twist
                else:
                    stamp, twist = bag_time * 1e-9, message
                data['cmd'].append((stamp, twist.linear.x, twist.angular.z))
    finally:
        reader.close()
    streams: Dict[str, object] = {}
    for key, rows in data.items():
        if not rows:
            continue
        array = np.asarray(rows, dtype=np.float64)
        if key in ('odom', 'reference'):
            streams[key] = PoseStream(array[:, 0], array[:, 1:4])
        else:
            streams[key] = VelocityStream(array[:, 0], array[:, 1:3])
    if 'reference' not in streams:
        raise InputError(f'{path}: {reference_topic} has no messages')
    return streams


def read_csv(path: str) -> Dict[str, object]:
    """Read the streams from a CSV file (see the module docstring for the columns)."""
    file = Path(path)
    if not file.is_file():
        raise InputError(f'{path}: no such file')
    try:
        with open(file, newline='') as handle:
            lines = [line for line in handle if line.strip() and not line.lstrip().startswith('#')]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f'{path}: cannot read: {exc}') from None
    if len(lines) < 2:
        raise InputError(f'{path}: needs a header row and data rows')
    header = [name.strip() for name in lines[0].strip().split(',')]
    unknown = [name for name in header if name not in CSV_COLUMNS]
    if unknown:
        raise InputError(f'{path}: unknown column(s) {unknown}; expected some of {CSV_COLUMNS}')
    for required in ('t', 'ref_x', 'ref_y', 'ref_yaw'):
        if required not in header:
            raise InputError(f'{path}: missing column {required!r}')
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.strip().split(',')
        if len(cells) != len(header):
            raise InputError(f'{path}: row {number} has {len(cells)} cells, header has '
                             f'{len(header)}')
        try:
            rows.append([float(c) if c.strip() else math.nan for c in cells])
        except ValueError:
            raise InputError(f'{path}: row {number} has a cell that is not a number') from None
    table = np.asarray(rows, dtype=np.float64)
    column = {name: table[:, i] for i, name in enumerate(header)}
    streams: Dict[str, object] = {}

    def poses(prefix: str) -> Optional[PoseStream]:
        names = [f'{prefix}_x', f'{prefix}_y', f'{prefix}_yaw']
        if not all(name in column for name in names):
            return None
        values = np.stack([column[name] for name in names], axis=1)
        present = np.all(np.isfinite(values), axis=1) & np.isfinite(column['t'])
        return PoseStream(column['t'][present], values[present]) if np.any(present) else None

    reference = poses('ref')
    if reference is None:
        raise InputError(f'{path}: no complete reference rows (ref_x, ref_y, ref_yaw)')
    streams['reference'] = reference
    odom = poses('odom')
    if odom is not None:
        streams['odom'] = odom
    if 'v' in column and 'omega' in column:
        values = np.stack([column['v'], column['omega']], axis=1)
        present = np.all(np.isfinite(values), axis=1) & np.isfinite(column['t'])
        if np.any(present):
            streams['cmd'] = VelocityStream(column['t'][present], values[present])
    return streams


# --- output -----------------------------------------------------------------------------------

def result_to_dict(result: CalibrationResult) -> dict:
    """Return a JSON-serialisable summary of a calibration result."""
    fit = result.fit
    low, high = fit.interval(0.95)
    held = result.heldout

    def finite(value):
        value = float(value)
        return value if math.isfinite(value) else None

    summary = {
        'model': result.model,
        'distribution': fit.distribution,
        'alphas': [0.0 if b else float(a) for a, b in zip(fit.alphas, fit.at_bound)],
        'ci95_low': [finite(x) for x in low],
        'ci95_high': [finite(x) for x in high],
        'se_log': [finite(x) for x in fit.standard_errors('hessian')],
        'se_log_sandwich': [finite(x) for x in fit.standard_errors('sandwich')],
        'at_bound': [bool(b) for b in fit.at_bound],
        'intervals_cut': result.intervals_cut,
        'intervals_used': result.intervals_used,
        'dropped': result.dropped,
        'notes': result.notes,
        'kinds': result.kind_counts,
        'outlier_fraction': fit.outlier_fraction,
        'outliers': int(np.count_nonzero(fit.outliers)),
        'log_likelihood_per_interval': fit.model_log_likelihood / max(fit.n_intervals, 1),
        'nav2_log_likelihood_per_interval': result.nav2_log_likelihood /
        max(fit.n_intervals, 1),
        'fit_seconds': fit.seconds,
        'corrections': result.corrections,
        'time_offset_estimate': [finite(x) for x in result.time_offset_estimate],
        'reference_jitter': result.reference_jitter,
        'systematic': {name: {'value': finite(getattr(result.systematic, name).value),
                              'stderr': finite(getattr(result.systematic, name).stderr)}
                       for name in ('translation_scale', 'rotation_scale', 'heading_offset',
                                    'lever_arm_x', 'lever_arm_y')},
        'warnings': result.warnings,
        'settings': {k: v for k, v in vars(result.settings).items()},
    }
    if held is not None:
        summary['heldout'] = {
            'folds': held.folds,
            'mean_log_likelihood': float(np.mean(held.log_likelihood)),
            'nav2_mean_log_likelihood': float(np.mean(held.nav2_log_likelihood)),
            'coverage': {name: {kind: {str(level): {'fraction': finite(value[0]),
                                                    'intervals': value[1]}
                                       for level, value in levels.items()}
                                for kind, levels in table.items()}
                         for name, table in held.coverage.items()},
        }
    return summary


def plot_calibration(results: Sequence[CalibrationResult], path: str) -> None:
    """
    Write the calibration plot (PNG): per result, predicted spread against observed error.

    One row per result: three panels (one per error variable) with each held-out interval's
    predicted standard deviation against its absolute error (log-log; the fitted alphas and, in
    grey, Nav2's defaults) and the RMS error in bins of predicted spread, which lies on the
    diagonal for a calibrated model; a fourth panel with the held-out coverage of the 50/90/99 %
    regions by kind of motion. Needs matplotlib.
    """
    try:
        import matplotlib
        matplotlib.use('Agg')
        from matplotlib import pyplot
    except ImportError as exc:
        raise InputError(f'the plot needs matplotlib ({exc})') from None
    from .calibration import ERROR_NAMES
    figure, axes = pyplot.subplots(len(results), 4, figsize=(17, 4.2 * len(results)),
                                   squeeze=False)
    for row, result in zip(axes, results):
        held = result.heldout
        names = ERROR_NAMES[result.model]
        for k in range(3):
            ax = row[k]
            spread, error = held.spread[:, k], np.abs(held.errors[:, k])
            nav2 = held.nav2_spread[:, k]
            keep = (spread > 0) & np.isfinite(spread)
            floor = max(float(np.min(spread[keep])) if np.any(keep) else 1e-12, 1e-12)
            shown = np.maximum(error, floor * 1e-2)
            ax.loglog(nav2[keep], shown[keep], '.', color='0.75', ms=2,
                      label=f'Nav2 defaults ({NAV2_DEFAULT_ALPHA})')
            ax.loglog(spread[keep], shown[keep], '.', color='tab:blue', ms=2, alpha=0.5,
                      label='fitted (held-out)')
            if np.count_nonzero(keep) >= 20:
                edges = np.quantile(spread[keep], np.linspace(0, 1, 11))
                centres, rms = [], []
                for low, high in zip(edges[:-1], edges[1:]):
                    inside = keep & (spread >= low) & (spread <= high)
                    if np.count_nonzero(inside) >= 5:
                        centres.append(float(np.sqrt(low * high)) if low > 0 else high)
                        rms.append(float(np.sqrt(np.mean(np.square(held.errors[inside, k])))))
                ax.loglog(centres, rms, 'o-', color='tab:red', label='RMS error per bin')
            span = np.array([min(floor, np.min(shown[keep])) if np.any(keep) else floor,
                             max(np.max(spread[keep]) if np.any(keep) else 1.0,
                                 np.max(shown[keep]) if np.any(keep) else 1.0)])
            ax.loglog(span, span, 'k--', lw=1, label='error = predicted sd')
            ax.set_xlabel(f'predicted sd of {names[k]}')
            ax.set_ylabel(f'|error| of {names[k]}')
            ax.set_title(f'{result.model} / {result.fit.distribution}: {names[k]}', fontsize=10)
            if k == 0:
                ax.legend(fontsize=7, loc='upper left')
        ax = row[3]
        levels = result.settings.levels
        kinds = [kind for kind in KINDS + ('all',)
                 if held.coverage['fitted'][kind][levels[0]][1] > 0]
        width = 0.8 / (2 * len(levels))
        for i, level in enumerate(levels):
            for j, (name, colour) in enumerate((('fitted', 'tab:blue'), ('nav2', '0.6'))):
                values = [held.coverage[name][kind][level][0] for kind in kinds]
                offset = (2 * i + j) * width - 0.4 + width / 2
                ax.bar(np.arange(len(kinds)) + offset, values, width, color=colour,
                       alpha=0.45 + 0.25 * i, label=f'{name} {int(100 * level)}%')
            ax.axhline(level, color='k', lw=0.8, ls=':')
        ax.set_xticks(np.arange(len(kinds)))
        ax.set_xticklabels([f'{kind}\n(n={held.coverage["fitted"][kind][levels[0]][1]})'
                            for kind in kinds])
        ax.set_ylim(0, 1.05)
        ax.set_ylabel('held-out fraction of truths inside the region')
        ax.set_title('coverage of the 50/90/99% regions (dotted: nominal)', fontsize=10)
        ax.legend(fontsize=6, ncol=3, loc='lower right')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)


# --- command line -----------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """Return the command's argument parser."""
    parser = argparse.ArgumentParser(
        prog='motion_model_calibrate',
        description='Fit the motion models\' alphas (maximum likelihood) to odometry or '
                    'velocities against reference poses, from a rosbag2 or a CSV file.',
        epilog='CSV columns: t,odom_x,odom_y,odom_yaw,v,omega,ref_x,ref_y,ref_yaw (s, m, rad, '
               'm/s, rad/s; empty cells where a stream has no sample).')
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--bag', help='rosbag2 directory (sqlite3 or mcap)')
    source.add_argument('--csv', help='CSV file (see the epilog for the columns)')
    parser.add_argument('--odom-topic', default='/odom', help='nav_msgs/Odometry topic')
    parser.add_argument('--reference-topic', default='/ground_truth',
                        help='reference poses: PoseStamped, PoseWithCovarianceStamped, '
                             'Odometry or TransformStamped (default: %(default)s)')
    parser.add_argument('--cmd-topic', default='/cmd_vel', help='Twist or TwistStamped topic')
    parser.add_argument('--model', choices=('odometry', 'velocity', 'both'), default='both',
                        help='which model to fit (default: %(default)s)')
    parser.add_argument('--velocity-source', choices=('cmd_vel', 'odom'), default='cmd_vel',
                        help='velocity model input: commands or the odometry twist, as the '
                             'node\'s velocity_source (default: %(default)s)')
    parser.add_argument('--distribution', choices=('normal', 'triangular', 'both'),
                        default='both', help='noise distribution(s) to fit')
    parser.add_argument('--yaml-distribution', choices=('normal', 'triangular', 'best'),
                        default='normal', help='whose alphas go into the YAML: the node\'s '
                        'distribution, or the better by held-out likelihood')
    gates = parser.add_argument_group('the node\'s settings (intervals are cut like the node)')
    gates.add_argument('--update-min-d', type=float, default=0.25, help='m')
    gates.add_argument('--update-min-a', type=float, default=0.2, help='rad')
    gates.add_argument('--min-translation', type=float, default=0.01, help='m')
    gates.add_argument('--no-fold-reverse', action='store_true')
    gates.add_argument('--update-rate', type=float, default=10.0, help='Hz (velocity model)')
    gates.add_argument('--cmd-vel-timeout', type=float, default=0.5, help='s')
    data = parser.add_argument_group('alignment and robustness')
    data.add_argument('--max-reference-gap', type=float, default=0.5,
                      help='longest reference gap to interpolate across, s')
    data.add_argument('--time-offset', default='0',
                      help='s added to the control stamps to query the reference, or "auto" '
                           '(estimate and apply); default 0 (estimate is reported)')
    data.add_argument('--reference-correction', choices=('auto', 'on', 'off'), default='auto',
                      help='correct the reference\'s heading offset and lever arm '
                           '(auto: when significant)')
    data.add_argument('--correct-scale', action='store_true',
                      help='also rescale the control by the estimated scale errors')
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


def _settings(args: argparse.Namespace, distribution: str) -> CalibrationSettings:
    if args.time_offset == 'auto':
        time_offset = None
    else:
        try:
            time_offset = float(args.time_offset)
        except ValueError:
            raise InputError(f'--time-offset must be a number of seconds or "auto", got '
                             f'{args.time_offset!r}') from None
    return CalibrationSettings(
        distribution=distribution, update_min_d=args.update_min_d,
        update_min_a=args.update_min_a, min_translation=args.min_translation,
        fold_reverse=not args.no_fold_reverse, update_rate=args.update_rate,
        cmd_vel_timeout=args.cmd_vel_timeout, max_reference_gap=args.max_reference_gap,
        time_offset=time_offset, reference_correction=args.reference_correction,
        correct_scale=args.correct_scale, robust=not args.no_robust,
        max_outlier_fraction=args.max_outlier_fraction, ill_conditioned=args.ill_conditioned,
        reference_jitter=args.reference_jitter, folds=args.folds, seed=args.seed).validate()


def run(args: argparse.Namespace, out=None) -> int:
    """Run the calibration for parsed arguments; return the exit status."""
    out = sys.stdout if out is None else out
    models = ['odometry', 'velocity'] if args.model == 'both' else [args.model]
    need_cmd = 'velocity' in models and args.velocity_source == 'cmd_vel'
    if args.bag:
        streams = read_bag(args.bag, args.odom_topic, args.reference_topic,
                           args.cmd_topic if need_cmd else None,
                           need_odom='odometry' in models or args.velocity_source == 'odom',
                           need_cmd=need_cmd)
        source = f'bag {args.bag}: odometry {args.odom_topic}, reference ' \
                 f'{args.reference_topic}' + (f', commands {args.cmd_topic}' if need_cmd else '')
    else:
        streams = read_csv(args.csv)
        source = f'CSV {args.csv}'
    velocities = streams.get('twist') if args.velocity_source == 'odom' else streams.get('cmd')
    if args.csv and args.velocity_source == 'odom':
        velocities = streams.get('cmd')  # the CSV's v, omega are whatever was measured
    available = []
    for model in models:
        if model == 'odometry' and 'odom' not in streams:
            if args.model != 'both':
                raise InputError('the odometry model needs odometry poses '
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
            if model == 'odometry':
                result = calibrate_odometry(streams['odom'], streams['reference'], settings)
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
        text = parameter_yaml(chosen, model=chosen[0].model, write_settings=args.write_settings,
                              source=source, velocity_source=args.velocity_source)
        Path(args.output).write_text(text)
        picked = ', '.join(f'{r.model}/{r.fit.distribution}' for r in chosen)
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
    """Console entry point; returns the exit status (2 on bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (InputError, CalibrationError) as exc:
        print(f'motion_model_calibrate: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'motion_model_calibrate: error: {exc}', file=sys.stderr)
        return 2


__all__ = ['build_parser', 'main', 'plot_calibration', 'read_bag', 'read_csv',
           'result_to_dict', 'run']


if __name__ == '__main__':
    sys.exit(main())
