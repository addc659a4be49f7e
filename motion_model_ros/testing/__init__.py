"""
A testing kit for stacks that use the motion model node: topic-level tests with bag replay.

Enable its fixtures in a test module or your top-level ``conftest.py``::

    pytest_plugins = ['motion_model_ros.testing']

(an explicit opt-in rather than an auto-loaded ``pytest11`` entry point: the plugin isolates
the test process's DDS, which no unrelated pytest run of a ROS workspace should get unasked).

Fixtures:

* ``motion_model_node(parameters=None, params_files=(), namespace=None, use_sim_time=None,
  lifecycle_state=None, ...)`` starts the node as a process, stopped at teardown;
* ``ros_process(command, ...)`` starts any command (your nodes) the same way;
* ``ros_client(namespace='', ...)`` connects a :class:`RosClient` that publishes odometry,
  commands, initial poses, particle sets and ``/clock`` and records clouds and estimates;
* ``sample_bag``: the package's sample bag (a 53 s loop with ground truth);
* ``ros_domain_id``: the domain id of the run.

Helpers: :func:`replay_bag` plays a bag into the stack (``/clock`` for sim time) and records
topics; :func:`read_clouds`, :func:`read_estimates`, :func:`read_path` read bags;
:func:`tracking_error`, :func:`assert_tracks`, :func:`assert_spread_below`,
:func:`cloud_spread`, :func:`pose_error` measure and assert.

DDS discipline: every process the kit starts, and its in-process clients, run with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` claimed with a lock file
for this test process (:mod:`.environment`). The nodes' own configuration (parameters,
parameter files, remaps) is passed through unchanged.
"""

from .assertions import (assert_clouds_finite, assert_spread_below, assert_tracks,
                         cloud_mean, cloud_spread, compose, pose_error, position_spread,
                         tracking_error, TrackingError)
from .bags import (BagCloud, BagEstimate, BagPath, read_clouds, read_estimates, read_path,
                   replay_bag, ReplayError)
from .environment import (claim_domain_id, is_isolated, isolate_this_process,
                          isolated_environment)
from .processes import format_parameter, NodeProcess, ros_arguments, RosProcess

try:
    import pytest  # noqa: F401
except ImportError:  # pragma: no cover - the helpers work without pytest, the fixtures not
    pass
else:
    from .plugin import (  # noqa: F401
        motion_model_node, pytest_configure, pytest_report_header, pytest_unconfigure,
        ros_client, ros_domain_id, ros_process, sample_bag)

#: Names of :mod:`.client`, imported on first use: it imports rclpy, which the environment
#: helpers (imported by the project's conftest and scripts before DDS is set up) need not.
_CLIENT_NAMES = ('Cloud', 'drive_lifecycle', 'now_stamp', 'RosClient', 'seconds_stamp',
                 'stamp_seconds', 'status_values', 'wait_for_graph', 'wait_until')


def __getattr__(name: str):
    """Import the client's names on first use."""
    if name in _CLIENT_NAMES:
        from . import client
        return getattr(client, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


__all__ = [
    'assert_clouds_finite', 'assert_spread_below', 'assert_tracks', 'BagCloud', 'BagEstimate',
    'BagPath', 'claim_domain_id', 'Cloud', 'cloud_mean', 'cloud_spread', 'compose',
    'drive_lifecycle', 'format_parameter', 'is_isolated', 'isolate_this_process',
    'isolated_environment', 'NodeProcess', 'now_stamp', 'pose_error', 'position_spread',
    'read_clouds', 'read_estimates', 'read_path', 'replay_bag', 'ReplayError',
    'ros_arguments', 'RosClient', 'RosProcess', 'seconds_stamp', 'stamp_seconds',
    'status_values', 'wait_for_graph', 'wait_until',
    'tracking_error', 'TrackingError',
]
