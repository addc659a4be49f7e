"""Noise drawn ahead of time (e.g. on another thread) gives bit-identical samples."""

import threading

import numpy as np
import pytest

from motion_model_ros import (draw_sampler_noise, sample_motion_model_odometry,
                              sample_motion_model_velocity)

ODOMETRY_U = np.array([[0.0, 0.0, 0.1], [0.3, 0.1, 0.4]])
ALPHAS4 = (0.1, 0.05, 0.2, 0.01)
ALPHAS6 = (0.1, 0.05, 0.05, 0.1, 0.02, 0.02)


def _sample(model, particles, rng, **kwargs):
    if model == 'odometry':
        return sample_motion_model_odometry(ODOMETRY_U, particles, ALPHAS4, rng, **kwargs)
    return sample_motion_model_velocity((0.5, -0.3), particles, 0.1, ALPHAS6, rng, **kwargs)


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
@pytest.mark.parametrize('distribution', ['normal', 'normal_12', 'triangular'])
@pytest.mark.parametrize('count', [1, 1000, 40000])  # 40000 spans three sampler blocks
def test_prepared_noise_is_bit_identical(model, distribution, count):
    particles = np.random.default_rng(7).standard_normal((count, 3))
    inline = _sample(model, particles, np.random.default_rng(3), distribution=distribution)
    rng = np.random.default_rng(3)
    prepared = draw_sampler_noise(rng, distribution, count)
    ahead = _sample(model, particles, rng, distribution=distribution,
                    prepared_noise=prepared)
    np.testing.assert_array_equal(ahead, inline)
    # both generators are in the same state afterwards: the next draws agree too
    reference = np.random.default_rng(3)
    _sample(model, particles, reference, distribution=distribution)
    assert rng.standard_normal() == reference.standard_normal()


def test_noise_drawn_on_another_thread():
    particles = np.zeros((50000, 3))
    inline = _sample('odometry', particles, np.random.default_rng(11))
    rng = np.random.default_rng(11)
    box = {}
    worker = threading.Thread(target=lambda: box.update(
        noise=draw_sampler_noise(rng, 'normal', particles.shape[0])))
    worker.start()
    worker.join()
    np.testing.assert_array_equal(
        _sample('odometry', particles, rng, prepared_noise=box['noise']), inline)


def test_prepared_noise_of_the_wrong_size_is_rejected():
    with pytest.raises(ValueError, match='prepared_noise'):
        _sample('odometry', np.zeros((10, 3)), np.random.default_rng(0),
                prepared_noise=np.zeros(12))
