"""The bag figure: a bag's odometry through the prediction engine."""

import numpy as np

from motion_model_ros import figures

from .common import CONFIG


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
