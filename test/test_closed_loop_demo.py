"""
The closed-loop demo: node alone against node plus the position-fix example, over a bag.

A 20 s sample bag (the first leg, a turn, most of the second leg) at replay rate 4, 1000
particles. The open-loop spread grows to 1.4 m over this stretch (default alphas 0.2), the
closed-loop one stays near the fixes' 0.2 m noise. The mean's error is bounded by that noise
(0.2 m per fix, a fix a second: RMS about 0.18 m measured); over this stretch the odometry is
still good, so the open-loop mean is not much worse (0.21 m): the full loop in the README
figure shows the difference (0.74 m against 0.18 m), checked by test_readme_kit_example.
"""

import os

import pytest

from motion_model_ros.bags.sample_bag import write_sample_bag
from motion_model_ros.examples import closed_loop
from motion_model_ros.testing import isolated_environment
from motion_model_ros.testing.processes import PACKAGE_PARENT

pytestmark = pytest.mark.ros


def test_closed_loop_bounds_the_spread_and_tracks(tmp_path):
    bag = write_sample_bag(tmp_path / 'bag', duration=20.0, seed=0).path
    env = isolated_environment()
    env['PYTHONPATH'] = os.pathsep.join(
        [str(PACKAGE_PARENT)] + [p for p in [env.get('PYTHONPATH')] if p])
    results = closed_loop.run(tmp_path, env, bag=bag, particles=1000, rate=4.0, stream=None)
    open_loop, closed = results['open loop'], results['closed loop']
    print('\n' + open_loop.summary() + '\n' + closed.summary())
    assert len(open_loop.clouds) > 20 and len(closed.clouds) > 20
    assert closed.corrections >= 12  # a fix a second once clouds flow
    assert open_loop.spread[-1] > 0.8  # it spreads...
    assert closed.spread.max() < 0.5  # ...and the loop bounds it
    assert closed.rms_error < 0.3  # 1.5 times the fixes' noise
    figure = closed_loop.draw_figure(results, bag, tmp_path / 'closed_loop.png')
    assert figure.stat().st_size > 10_000
