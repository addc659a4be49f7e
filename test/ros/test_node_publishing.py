"""
Publishing cost and QoS: no cloud encoding without subscribers, late joiners, remapping.

"No publish work without a subscriber" is checked with the node's own counters (logged in its
statistics line at shutdown) rather than with timing: a count is exact and independent of the
machine's load, and the counter sits right next to the skipped ``encode_pose_array`` call.
"""

import re
import signal
import time

import pytest
from ros_harness import NodeProcess, RosClient

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def node():
    # remapped input, namespaced node: topic names are relative
    process = NodeProcess({'num_particles': 5000, 'random_seed': 2},
                          namespace='/robot', remaps=['odom:=wheel/odom']).start()
    yield process
    process.close()


def _stamp(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


def test_no_publish_work_without_subscribers_and_late_joiners(node):
    silent = RosClient('/robot', cloud=False, estimate=False, odom_topic='wheel/odom')
    blind = viewer = None
    try:
        # nobody listens: the cloud is not encoded; the estimate is (every update, so that
        # its transient-local history is current)
        silent.wait_for_node()
        quiet = [silent.odometry((0.0, 0.0, 0.0))]  # initialises the cloud: a publish
        time.sleep(0.05)
        quiet.append(silent.move((0.3, 0.0, 0.0)))  # crosses update_min_d
        time.sleep(0.3)

        # a late pose_estimate subscriber gets the current estimate (no new update needed)
        blind = RosClient('/robot', cloud=False, odom_topic='wheel/odom')
        blind.wait_for_node()
        first = blind.wait_for_estimate((0, 0), timeout=3.0)
        assert first is not None and _stamp(first) == quiet[-1]

        blind.odom_pose = silent.odom_pose.copy()  # the odometry goes on where it was
        mark = blind.mark()
        stamps = []
        for _ in range(3):
            time.sleep(0.05)
            stamps.append(blind.move((0.3, 0.0, 0.0)))
        assert blind.wait_for_estimate(mark, lambda m: _stamp(m) == stamps[-1]) is not None
        assert [_stamp(m) for m in blind.estimates_since(mark)] == stamps

        viewer = RosClient('/robot', odom_topic='wheel/odom')
        viewer.wait_for_node()
        # transient local: the late joiner got the latest estimate without a new update
        latched = viewer.wait_for_estimate((0, 0))
        assert latched is not None and _stamp(latched) == stamps[-1]
        # and the current cloud, sent when its subscription matched (volatile: no older one)
        current = viewer.wait_for_cloud((0, 0), timeout=3.0)
        assert current is not None and current.stamp == stamps[-1]
        assert [c.stamp for c in viewer.clouds] == [stamps[-1]]
        mark = viewer.mark()
        later = []
        for _ in range(2):
            time.sleep(0.05)
            later.append(blind.move((0.3, 0.0, 0.0)))
        assert viewer.wait_for_stamp(mark, later[-1]) is not None
        assert [c.stamp for c in viewer.clouds_since(mark)] == later
        assert all(c.poses.shape == (5000, 3) for c in viewer.clouds_since(mark))
    finally:
        for client in (silent, blind, viewer):
            if client is not None:
                client.close()

    assert node.stop(signal.SIGINT) == 0
    output = node.output
    assert 'Traceback' not in output and 'Failed to publish' not in output, output
    stats = dict(re.findall(r'(\w+)=(\d+)', re.search(r'statistics\]: (.*)', output).group(1)))
    assert int(stats['clouds_skipped_no_subscriber']) == len(quiet) + len(stamps)
    assert int(stats['clouds_published']) == len(later)
    assert int(stats['clouds_republished_for_new_subscriber']) == 1  # the viewer's
    assert int(stats['pose_estimates_published']) == len(quiet) + len(stamps) + len(later)
    assert int(stats['updates']) == len(quiet) - 1 + len(stamps) + len(later)
