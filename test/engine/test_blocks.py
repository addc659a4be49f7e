"""
Sampler calls on several threads (engine.blocks): determinism, equivalence, shutdown.

Exact where the result is determined (the same seed and thread count give the same bits; the
estimate's sums do not depend on the thread count); statistical where it is not (different
thread counts draw different numbers from the same distribution), with tolerances from the
sample size.
"""

import dataclasses
import math
import threading

import numpy as np
import pytest

from motion_model_ros.core._kernels import BLOCK_SIZE
from motion_model_ros.core.particles import ParticleSet
from motion_model_ros.core.velocity_model import sample_motion_model_velocity
from motion_model_ros.engine import MotionPredictor
from motion_model_ros.engine.blocks import (block_bounds, BlockSampler, ESTIMATE_RUN_BLOCKS,
                                            MIN_THREAD_PARTICLES)
from motion_model_ros.engine.config import PredictorConfig

ALPHAS = (0.1, 0.05, 0.05, 0.1, 0.02, 0.02)
CONTROL = (0.5, 0.3)
DT = 0.1
N = 4 * MIN_THREAD_PARTICLES + 7  # every thread count below gets full blocks
#: z-score bound of each statistical comparison (two-sided 1e-6 per comparison)
Z = 4.9


def _block_threads():
    return [t for t in threading.enumerate() if t.name.startswith('motion-block')]


def _velocity(block, rng):
    sample_motion_model_velocity(CONTROL, block, DT, ALPHAS, rng, out=block,
                                 check_finite=False)


def _cloud(threads, seed=5, n=N, updates=3):
    sampler = BlockSampler(np.random.SeedSequence(seed), threads)
    poses = np.zeros((n, 3))
    try:
        for _ in range(updates):
            sampler.run(_velocity, poses)
    finally:
        sampler.close()
    return poses


def test_block_bounds_are_contiguous_and_cover_the_cloud():
    assert block_bounds(10, 3) == [slice(0, 3), slice(3, 6), slice(6, 10)]
    assert block_bounds(2, 3) == [slice(0, 0), slice(0, 1), slice(1, 2)]


@pytest.mark.parametrize('threads', [1, 2, 3])
def test_the_same_seed_and_thread_count_give_the_same_cloud(threads):
    assert np.array_equal(_cloud(threads), _cloud(threads))
    assert not np.array_equal(_cloud(threads), _cloud(threads, seed=6))


def test_each_block_is_the_plain_sampler_with_its_spawned_generator():
    expected = np.zeros((N, 3))
    children = np.random.SeedSequence(5).spawn(2)
    for bound, child in zip(block_bounds(N, 2), children):
        rng = np.random.default_rng(child)
        for _ in range(3):
            _velocity(expected[bound], rng)
    assert np.array_equal(_cloud(2), expected)


def test_small_calls_use_fewer_blocks():
    n = 2 * MIN_THREAD_PARTICLES - 1  # one block: the first generator on all of it
    expected = np.zeros((n, 3))
    _velocity(expected, np.random.default_rng(np.random.SeedSequence(5).spawn(4)[0]))
    assert np.array_equal(_cloud(4, n=n, updates=1), expected)


def _compare(a, b, what):
    """Means and variances of two independent samples agree within Z standard errors."""
    n = a.shape[0]
    for column, name in enumerate(('x', 'y', 'theta')):
        u, v = a[:, column], b[:, column]
        se_mean = math.sqrt((u.var() + v.var()) / n)
        assert abs(u.mean() - v.mean()) <= Z * se_mean, (what, name, 'mean')
        # variance of a sample variance: (m4 - s^4) / n, from the samples themselves
        spread = [((w - w.mean()) ** 4).mean() - w.var() ** 2 for w in (u, v)]
        se_var = math.sqrt(sum(spread) / n)
        assert abs(u.var() - v.var()) <= Z * se_var, (what, name, 'variance')


def test_thread_counts_give_statistically_equivalent_clouds():
    one = _cloud(1, seed=11)
    for threads in (2, 3):
        other = _cloud(threads, seed=12)
        assert not np.array_equal(one, other)
        _compare(one, other, f'{threads} threads')
    assert not _block_threads()


def _predictor(threads, **options):
    config = PredictorConfig(model='velocity', num_particles=N, random_seed=3,
                             initial_pose_from_odom=False, sampler_threads=threads, **options)
    return MotionPredictor(config)


def _drive(engine):
    start = engine.particles.poses.copy()
    engine.handle_command(0.0, 0.5, 0.3)
    for k in range(1, 6):
        engine.advance(k * 0.1)
    assert engine.update_count == 5 and not np.array_equal(engine.particles.poses, start)
    return engine.particles.poses.copy()


def test_the_engine_on_one_thread_is_unchanged_and_on_two_is_reproducible():
    plain = MotionPredictor(PredictorConfig(model='velocity', num_particles=N, random_seed=3,
                                            initial_pose_from_odom=False))
    one = _predictor(1)
    two, again = _predictor(2), _predictor(2)
    try:
        assert np.array_equal(_drive(plain), _drive(one))
        cloud = _drive(two)
        assert np.array_equal(cloud, _drive(again))
        assert not np.array_equal(cloud, one.particles.poses)
        _compare(one.particles.poses, cloud, 'engine')
        assert _block_threads()  # the pool runs while the engine is open
    finally:
        for engine in (plain, one, two, again):
            engine.close()
    assert not _block_threads()


@pytest.mark.parametrize('count', [9 * BLOCK_SIZE + 5,  # thread runs of 5 and 4 + 1 blocks
                                   2 * (2 * ESTIMATE_RUN_BLOCKS + 1) * BLOCK_SIZE - 3])
def test_the_estimate_is_the_same_bits_on_any_thread_count(count):
    """Threads visit runs of blocks, in pieces of ESTIMATE_RUN_BLOCKS: the serial bits."""
    rng = np.random.default_rng(2)
    cloud = ParticleSet(np.column_stack([rng.normal(100.0, 1.0, (count, 2)),
                                         rng.uniform(-math.pi, math.pi, count)]))
    mean, covariance = cloud.mean(), cloud.covariance()
    for threads in (2, 3, 4):
        sampler = BlockSampler(np.random.SeedSequence(0), threads)
        try:
            assert np.array_equal(cloud.mean(sampler.each_block), mean)
            assert np.array_equal(cloud.covariance(visit=sampler.each_block), covariance)
        finally:
            sampler.close()
    engine = _predictor(2)
    try:
        engine.particles = cloud
        estimate = engine.estimate()
    finally:
        engine.close()
    assert np.array_equal(estimate[0], mean) and np.array_equal(estimate[1], covariance)


def test_an_error_in_one_block_waits_for_the_others_and_is_raised():
    sampler = BlockSampler(np.random.SeedSequence(0), 3)
    done = []

    def sample(block, rng):
        if block.shape[0] and block[0, 0] == 1.0:
            raise ValueError('block 1 failed')
        block += 2.0
        done.append(block.shape[0])
    poses = np.zeros((N, 3))
    poses[block_bounds(N, 3)[1]] = 1.0
    with pytest.raises(ValueError, match='block 1 failed'):
        sampler.run(sample, poses)
    assert sorted(done) == sorted(b.stop - b.start for i, b in enumerate(block_bounds(N, 3))
                                  if i != 1)
    sampler.close()
    sampler.close()  # idempotent
    assert not _block_threads()


@pytest.mark.parametrize('threads', [0, -1, 1.5, True, '2'])
def test_a_bad_thread_count_is_rejected(threads):
    with pytest.raises(ValueError, match='threads'):
        BlockSampler(np.random.SeedSequence(0), threads)
    with pytest.raises(ValueError, match='sampler_threads'):
        dataclasses.replace(PredictorConfig(), sampler_threads=threads).validate()


def test_reconfiguring_the_thread_count_keeps_the_engine_working():
    engine = _predictor(2)
    try:
        _drive(engine)
        engine.reconfigure(dataclasses.replace(engine.config, sampler_threads=1))
        assert not _block_threads()
        engine.handle_command(0.55, 0.5, 0.3)
        engine.advance(0.7)
        assert np.isfinite(engine.particles.poses).all()
    finally:
        engine.close()


def test_a_sampler_error_on_threads_leaves_the_cloud_to_be_checked():
    """Blocks that ran before another raised were not all checked: the next check looks."""
    engine = _predictor(2)

    def failing(control, block, rng, distribution, out, **options):
        block[0, 0] = math.nan  # written, then the call fails before its own check
        raise ValueError('sampler failed')
    try:
        with pytest.raises(ValueError, match='sampler failed'):
            engine._sample(failing, None)
        assert engine._cloud_overflowed()
        assert not engine._cloud_overflowed()  # consumed
    finally:
        engine.close()
