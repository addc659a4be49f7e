"""
The diagnostics rules and the warning log in-process (no ROS): exact levels, lines and counts.

``status`` must give the README's OK / WARN / ERROR for each case; ``WarningLog`` must log a
kind once when it starts and once when it stops (only if it repeated), with the count.
"""

from motion_model_ros.ros import diagnostics
from motion_model_ros.ros.diagnostics import (ERROR, OK, QUIET_PERIOD, Rates, Snapshot, status,
                                              WARN, WARNING_TEXTS, WarningLog)


class _Logger:
    def __init__(self) -> None:
        self.lines = []

    def warning(self, text: str) -> None:
        self.lines.append(('WARN', text))

    def info(self, text: str) -> None:
        self.lines.append(('INFO', text))


def _log():
    clock = [0.0]
    logger = _Logger()
    return WarningLog(logger, clock=lambda: clock[0]), logger, clock


def test_a_repeating_warning_logs_at_start_and_at_stop_only():
    tracker, logger, clock = _log()
    for step in range(20):  # 2 Hz for 10 s (times exact in binary)
        clock[0] = step * 0.5
        tracker.warn('zero_stamp')
        tracker.check()
    assert logger.lines == [('WARN', WARNING_TEXTS['zero_stamp'] + ' [zero_stamp; further ones '
                             'counted in /diagnostics until they stop for 10 s]')]
    assert tracker.active == ('zero_stamp',) and tracker.counts == {'zero_stamp': 20}
    clock[0] = 9.5 + QUIET_PERIOD - 0.25  # not quiet long enough yet
    assert tracker.check() == [] and len(logger.lines) == 1
    clock[0] = 9.5 + QUIET_PERIOD
    assert tracker.check() == ['zero_stamp']
    assert logger.lines[1] == ('INFO', '[zero_stamp] stopped: 20 in 9.5 s')
    assert tracker.active == () and tracker.counts == {'zero_stamp': 20}
    # it starts again: a new start line, the count goes on
    clock[0] += 1.0
    tracker.warn('zero_stamp', 'detail')
    assert logger.lines[2][1].startswith(WARNING_TEXTS['zero_stamp'] + ' (detail) [zero_stamp;')
    assert tracker.counts == {'zero_stamp': 21}


def test_a_single_warning_logs_no_stop_line_and_kinds_are_independent():
    tracker, logger, clock = _log()
    tracker.warn('odometry_jump', 'moved 3 m')
    tracker.warn('malformed_message')
    clock[0] = 5.0
    tracker.warn('malformed_message')
    clock[0] = QUIET_PERIOD
    assert tracker.check() == ['odometry_jump']  # once: no stop line, nothing repeated
    assert [level for level, _ in logger.lines] == ['WARN', 'WARN']
    assert tracker.active == ('malformed_message',)
    clock[0] = 5.0 + QUIET_PERIOD
    assert tracker.check() == ['malformed_message']
    assert logger.lines[-1] == ('INFO', '[malformed_message] stopped: 2 in 5.0 s')


def test_rates_between_two_updates():
    clock = [10.0]
    rates = Rates(clock=lambda: clock[0])
    assert rates.update({'odom': 5}) == {'odom': 0.0}  # no interval yet
    clock[0] = 12.0
    assert rates.update({'odom': 105, 'cmd_vel': 4}) == {'odom': 50.0, 'cmd_vel': 2.0}
    clock[0] = 13.0
    assert rates.update({'odom': 105, 'cmd_vel': 4}) == {'odom': 0.0, 'cmd_vel': 0.0}


def _active(**changes):
    return Snapshot(**{'state': 'active', 'model': 'odometry', 'particles': 2000,
                       'update_rate': 12.5, **changes})


def test_status_rules():
    cases = [
        (_active(), OK, 'active, 12.5 updates/s'),
        (_active(active_warnings=('zero_stamp',)), WARN, 'repeating: zero_stamp'),
        (_active(anchored=False), WARN, 'waiting for the first odometry pose'),
        (_active(state='inactive'), WARN, 'inactive: nothing published'),
        (Snapshot(state='unconfigured'), WARN, 'unconfigured: nothing published'),
        (Snapshot(state='finalized'), WARN, 'finalized: nothing published'),
        (Snapshot(state='unconfigured', configure_error='invalid parameters: num_particles'),
         ERROR, 'configure failed: invalid parameters: num_particles'),
        (_active(active_warnings=('cloud_not_published', 'zero_stamp')), ERROR,
         'repeating: cloud_not_published, zero_stamp'),
        (_active(state='inactive', active_warnings=('non_finite_cloud',)), ERROR,
         'repeating: non_finite_cloud'),
    ]
    for snapshot, level, message in cases:
        assert status(snapshot)[:2] == (level, message), snapshot


def test_status_values_name_every_figure():
    snapshot = _active(input_rates={'odom': 50.0, 'cmd_vel': 10.0},
                       inputs_received={'odom': 500, 'cmd_vel': 100},
                       input_publishers={'odom': ('/robot/wheel/odom', 1),
                                         'cmd_vel': ('/robot/cmd_vel', 0)}, inputs_lost=3,
                       inputs_rejected=2, clouds_coalesced=7, inputs_coalesced=4, updates=480,
                       clouds_published=470, estimates_published=480,
                       last_update_latency=0.0021234, warnings={'zero_stamp': 9},
                       active_warnings=('zero_stamp',))
    values = dict(status(snapshot)[2])
    assert values == {
        'lifecycle state': 'active', 'model': 'odometry', 'particles': '2000',
        'cloud anchored': 'true', 'update rate (Hz)': '12.50', 'cmd_vel rate (Hz)': '10.00',
        'odom rate (Hz)': '50.00', 'cmd_vel received': '100', 'odom received': '500',
        'cmd_vel topic': '/robot/cmd_vel', 'cmd_vel publishers': '0',
        'odom topic': '/robot/wheel/odom', 'odom publishers': '1',
        'input messages lost': '3', 'input messages rejected': '2', 'updates coalesced': '7',
        'input messages coalesced': '4', 'updates': '480', 'clouds published': '470',
        'estimates published': '480',
        'last update latency (ms)': '2.123', 'active warnings': 'zero_stamp',
        'warning zero_stamp': '9'}
    assert dict(status(Snapshot(state='unconfigured', configure_error='x'))[2])[
        'configure error'] == 'x'


def test_every_rejected_or_error_kind_has_a_text():
    known = set(WARNING_TEXTS)
    assert known >= diagnostics.REJECTED_INPUT_KINDS
    assert known >= diagnostics.ERROR_KINDS
