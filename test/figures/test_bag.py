"""The bag figure: a bag's odometry through the prediction engine, or its recorded clouds."""

import math

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores

from motion_model_ros import figures
from motion_model_ros.ros.messages import stamp_to_seconds

from .common import check_png, CONFIG, write_odometry_bag


def test_bag_belief_follows_the_odometry(odometry_bag):
    """The bag figure's clouds: start at the first odometry pose, then spread along the path."""
    track = figures.read_odometry(odometry_bag)
    assert track.poses.shape == (len(track.stamps), 3) and np.all(np.diff(track.stamps) > 0)
    noise = figures.load_figure_noise('bag', CONFIG)
    clouds = figures.bag_belief(track, noise, 200, seed=3)
    assert len(clouds) >= 3
    stamp, count, first = clouds[0]
    assert count == 0 and stamp == track.stamps[0]
    np.testing.assert_allclose(first, np.tile(track.poses[0], (200, 1)))
    counts = [c for _, c, _ in clouds]
    assert counts == sorted(counts) and len(set(counts)) == len(counts)
    spreads = [np.trace(np.cov(cloud[:, :2].T)) for _, _, cloud in clouds]
    assert spreads[-1] > spreads[1] > 0.0  # uncertainty grows as the robot moves
    again = figures.bag_belief(track, noise, 200, seed=3)
    np.testing.assert_array_equal(again[-1][2], clouds[-1][2])  # fixed seed: reproducible


@pytest.fixture(scope='module')
def recorded_bag(tmp_path_factory, odometry_bag):
    """Record the node's output: motion_model_offline over the sample bag (no /odom)."""
    from motion_model_ros.bags.offline import run_offline

    out = tmp_path_factory.mktemp('recorded') / 'clouds'
    stats = run_offline(odometry_bag, out, {'num_particles': 300, 'random_seed': 4})
    assert stats.clouds > figures.bag.BAG_SNAPSHOTS
    return out, stats


def _clouds_read_by_rosbags(bag):
    """Every cloud of a bag as rosbags deserialises it (independent of the figure's decoder)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    clouds = []
    with Reader(bag) as reader:
        assert '/odom' not in {c.topic for c in reader.connections}
        connections = [c for c in reader.connections if c.topic == '/particlecloud']
        for connection, _, raw in reader.messages(connections=connections):
            message = store.deserialize_cdr(raw, connection.msgtype)
            stamp = stamp_to_seconds(message.header.stamp)  # as the node reads it
            clouds.append((stamp, np.array([
                (p.position.x, p.position.y,
                 2.0 * math.atan2(p.orientation.z, p.orientation.w)) for p in message.poses])))
    return clouds


def test_a_recording_of_the_node_gives_its_recorded_clouds(recorded_bag):
    """Without /odom but with particlecloud, the figure shows the clouds the bag holds."""
    bag, stats = recorded_bag
    data = figures.read_bag_figure(bag)
    assert isinstance(data, figures.RecordedClouds)
    assert data.topic == '/particlecloud' and data.count == stats.clouds
    expected = _clouds_read_by_rosbags(bag)
    assert len(expected) == stats.clouds
    indices = [index for _, index, _ in data.snapshots]
    assert indices == figures.snapshot_indices(stats.clouds, figures.bag.BAG_SNAPSHOTS)
    for stamp, index, poses in data.snapshots:
        assert stamp == expected[index][0]
        np.testing.assert_array_equal(poses[:, :2], expected[index][1][:, :2])
        np.testing.assert_allclose(np.cos(poses[:, 2] - expected[index][1][:, 2]), 1.0,
                                   rtol=0, atol=1e-12)
    np.testing.assert_allclose(data.means[:, :2],
                               [np.mean(cloud[:, :2], axis=0) for _, cloud in expected],
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(data.stamps, [stamp for stamp, _ in expected])


def test_a_bag_with_odometry_still_gives_its_odometry(odometry_bag):
    """With /odom the figure predicts the clouds from the odometry, as before."""
    assert isinstance(figures.read_bag_figure(odometry_bag), figures.OdometryTrack)


def test_the_command_draws_a_recording_of_the_node(recorded_bag, tmp_path, capsys):
    """``motion_model_figures OUT --bag RECORDING`` writes the bag figure instead of failing."""
    bag, _ = recorded_bag
    out = tmp_path / 'out'
    assert figures.main([str(out), '--only', 'bag', '--bag', str(bag)]) == 0
    assert capsys.readouterr().out.split() == [str(out / figures.FIGURE_FILES['bag'])]
    check_png(out / figures.FIGURE_FILES['bag'])


def test_a_bag_with_neither_names_both(tmp_path):
    """A bag without /odom and without clouds: the error says what the figure looks for."""
    bag = write_odometry_bag(tmp_path / 'wheel', np.zeros((3, 3)), topic='/wheel_odom')
    with pytest.raises(figures.BagError, match=r'odometry topic /odom not in the bag, nor '
                       r'recorded clouds \(geometry_msgs/msg/PoseArray on particlecloud\) '
                       r'\(it has /wheel_odom\)'):
        figures.read_bag_figure(bag)
