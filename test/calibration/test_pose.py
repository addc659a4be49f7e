"""
Pose-space judging and fitting with a noisy reference: exact values, then recovery.

Synthetic intervals come from the package's own samplers plus Gaussian reference noise at both
ends; tolerances are 4 reported standard errors (alphas, noise) or 4 binomial standard errors
(coverage), never tuned.
"""

import math

import numpy as np
import pytest

from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration import pose as cp
from motion_model_ros.calibration import robot
from motion_model_ros.core.odometry_model import sample_motion_model_odometry
from motion_model_ros.core.velocity_model import sample_motion_model_velocity

Z4 = 4.0


def test_reference_covariance_is_exact():
    motion = np.array([[0.3, 0.4, 0.1]])
    cov = ev.reference_covariance(motion, ev.ReferenceNoise(0.01, 0.02))[0]
    sp2, st2 = 1e-4, 4e-4
    lever = np.array([0.4, -0.3])  # d r_xy / d theta_a = (r_y, -r_x)
    expected = np.zeros((3, 3))
    expected[:2, :2] = 2 * sp2 * np.eye(2) + st2 * np.outer(lever, lever)
    expected[:2, 2] = expected[2, :2] = -st2 * lever
    expected[2, 2] = 2 * st2
    np.testing.assert_allclose(cov, expected, rtol=1e-15, atol=0)


def test_odometry_prediction_of_a_straight_drive_is_exact():
    u = np.array([[[1.0, 2.0, 0.5], [1.0 + 2 * math.cos(0.5), 2.0 + 2 * math.sin(0.5), 0.5]]])
    alphas = (0.1, 0.02, 0.03, 0.04)
    mean, cov = ev.odometry_prediction(u, alphas, 0.01, True)
    np.testing.assert_allclose(mean, [[2.0, 0.0, 0.0]], atol=1e-12)
    var_rot = 0.02 * 4.0  # alpha1 * 0 + alpha2 * trans^2, for rot1 and rot2
    var_trans = 0.03 * 4.0
    # x = trans (var_trans), y = trans * rot1 (4 var_rot), theta = rot1 + rot2
    expected = np.array([[var_trans, 0, 0], [0, 4 * var_rot, 2 * var_rot],
                         [0, 2 * var_rot, 2 * var_rot]])
    np.testing.assert_allclose(cov[0], expected, rtol=1e-12, atol=1e-15)


def test_velocity_prediction_of_a_straight_drive_is_exact():
    dt = 0.1
    pieces = np.array([[[0.5, 0.0]]])
    durations = np.array([[dt]])
    alphas = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    mean, cov = ev.velocity_prediction(pieces, durations, dt, alphas)
    np.testing.assert_allclose(mean, [[0.05, 0.0, 0.0]], atol=1e-15)
    var_v, var_w, var_g = 0.1 * 0.25, 0.3 * 0.25, 0.5 * 0.25
    # d/dv = (dt, 0, 0); d/domega = (0, v dt^2 / 2, dt); d/dgamma = (0, 0, dt)
    g = np.array([[dt, 0, 0], [0, 0.5 * 0.5 * dt * dt, 0], [0, dt, dt]])
    expected = g @ np.diag([var_v, var_w, var_g]) @ g.T
    np.testing.assert_allclose(cov[0], expected, rtol=1e-6, atol=1e-15)


def test_gaussian_judge_is_exact_for_a_diagonal_covariance():
    cov = np.diag([4.0, 9.0, 0.25])[None]
    d2, log_p = ev.gaussian_judge(np.array([[2.0, 3.0, 0.5]]), np.zeros((1, 3)), cov)
    ridge = ev.RIDGE
    exact = 4 / (4 + ridge) + 9 / (9 + ridge) + 0.25 / (0.25 + ridge)
    assert d2[0] == pytest.approx(exact, rel=1e-14)
    expected = -0.5 * (exact + math.log((4 + ridge) * (9 + ridge) * (0.25 + ridge))) \
        - 1.5 * math.log(2 * math.pi)
    assert log_p[0] == pytest.approx(expected, rel=1e-14)


def test_kinds():
    straight = [[0, 0, 0], [0.5, 0, 0]]
    turn = [[0, 0, 0], [0.001, 0, 1.0]]
    corner = [[0, 0, 0], [0.5, 0.2, 1.0]]
    still = [[0, 0, 0], [0.001, 0, 0.001]]
    kinds = ev.odometry_kinds(np.array([straight, turn, corner, still]), np.ones(4))
    assert [ev.JUDGE_KINDS[k] for k in kinds] == ['driving', 'turning', 'mixed', 'still']
    dt = 0.1
    pieces = np.array([[[0.5, 0.0], [0, 0]], [[0.0, 1.0], [0, 0]], [[0.5, 0], [0, 0]],
                       [[0, 0], [0, 0]], [[0.5, 0], [0.0, 1.0]]])
    durations = np.array([[dt, 0], [dt, 0], [0.05, 0], [0, 0], [0.05, 0.05]])
    kinds = ev.velocity_kinds(pieces, durations, dt)
    assert [ev.JUDGE_KINDS[k] for k in kinds] == ['driving', 'turning', 'mixed', 'still',
                                                  'mixed']


def _noisy(rng, poses, noise):
    scale = [noise.position, noise.position, noise.heading]
    return poses + rng.standard_normal(poses.shape) * scale


def odometry_data(seed, n, alphas, noise):
    """Driving, turning in place and standing still, sampled, with a noisy reference."""
    rng = np.random.default_rng(seed)
    prev = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                            rng.uniform(-3, 3, n)])
    trans = rng.uniform(0.05, 0.5, n)
    kind = rng.random(n)
    trans[kind < 0.3] = 0.0  # turning in place
    rot1 = np.where(kind < 0.3, 0.0, rng.normal(0, 0.2, n))
    rot2 = np.where(kind < 0.3, rng.uniform(-1, 1, n), rng.normal(0, 0.2, n))
    still = kind > 0.9
    trans[still], rot1[still], rot2[still] = 0.0, 0.0, 0.0
    heading = prev[:, 2] + rot1
    now = np.column_stack([prev[:, 0] + trans * np.cos(heading),
                           prev[:, 1] + trans * np.sin(heading), heading + rot2])
    u = np.stack([prev, now], axis=1)
    x_prev = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                              rng.uniform(-3, 3, n)])
    x_t = sample_motion_model_odometry(u, x_prev, alphas, rng)
    return u, _noisy(rng, x_prev, noise), _noisy(rng, x_t, noise)


def test_pose_objective_gradient_matches_finite_differences():
    noise = ev.ReferenceNoise(0.01, 0.005)
    u, x_prev, x_t = odometry_data(1, 500, (0.02, 0.005, 0.01, 0.002), noise)
    objective = cp._PoseObjective(cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True), True)
    theta = np.append(np.log([0.03, 0.004, 0.02, 0.001, 2e-4, 3e-5]), -3.0)
    _, gradient = objective(theta)
    step = 1e-6
    numeric = [(objective(theta + e)[0] - objective(theta - e)[0]) / (2 * step)
               for e in np.eye(theta.size) * step]
    np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-9)


def test_pose_fit_recovers_alphas_and_reference_noise():
    alphas = np.array([0.02, 0.005, 0.01, 0.002])
    noise = ev.ReferenceNoise(0.01, 0.005)
    u, x_prev, x_t = odometry_data(2, 3000, alphas, noise)
    fit = cp.fit_pose(cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True), robust=False)
    truth = np.log(np.concatenate([alphas, [noise.position ** 2, noise.heading ** 2]]))
    found = np.log(np.concatenate([fit.alphas, [fit.noise.position ** 2,
                                                fit.noise.heading ** 2]]))
    assert np.all(np.isfinite(fit.se_log))
    assert np.all(np.abs(found - truth) < Z4 * fit.se_log), (found - truth) / fit.se_log


def test_pose_stage_covers_held_out_intervals_at_the_nominal_rate():
    alphas = (0.02, 0.005, 0.01, 0.002)
    u, x_prev, x_t = odometry_data(3, 3000, alphas, ev.ReferenceNoise(0.01, 0.005))
    problem = cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True)
    kinds = ev.odometry_kinds(u, np.ones(len(problem)))
    stage = cp.pose_stage(problem, kinds, np.ones(len(problem), bool), {}, robust=False,
                          folds=3)
    for kind in ('driving', 'turning', 'still', 'all'):
        for level in (0.5, 0.9):
            fraction, count = stage.heldout.coverage[kind][level]
            assert count > 200
            # binomial standard error; the linearised cloud of these small alphas adds < 1 %
            tolerance = Z4 * math.sqrt(level * (1 - level) / count) + 0.01
            assert abs(fraction - level) < tolerance, (kind, level, fraction, count)
    # the fitted prediction beats Nav2's defaults on every kind
    for kind in ('driving', 'turning', 'still'):
        assert stage.heldout.mean_log_density[kind] >= stage.nav2.mean_log_density[kind]


def test_standing_still_velocity_intervals_measure_the_reference_noise():
    """Zero commands: no model spread, so the fit's noise is the reference's alone."""
    rng = np.random.default_rng(4)
    n, dt = 2000, 0.1
    pieces = np.zeros((n, 1, 2))
    durations = np.zeros((n, 1))
    moving = rng.random(n) < 0.5
    pieces[moving, 0] = np.column_stack([rng.uniform(0.1, 0.5, moving.sum()),
                                        rng.uniform(-1, 1, moving.sum())])
    durations[moving] = dt
    alphas = (0.05, 0.01, 0.02, 0.1, 0.01, 0.02)
    x_prev = np.zeros((n, 3))
    x_t = np.zeros((n, 3))
    for index in np.flatnonzero(moving):
        x_t[index] = sample_motion_model_velocity(pieces[index, 0], x_prev[index:index + 1], dt,
                                                  alphas, rng)[0]
    noise = ev.ReferenceNoise(0.002, 0.003)
    problem = cp.velocity_pose_problem(pieces, durations, dt, _noisy(rng, x_prev, noise),
                                       _noisy(rng, x_t, noise))
    fit = cp.fit_pose(problem, robust=False)
    assert abs(math.log(fit.noise.position ** 2 / noise.position ** 2)) < Z4 * fit.se_log[6]
    assert abs(math.log(fit.noise.heading ** 2 / noise.heading ** 2)) < Z4 * fit.se_log[7]


def test_robot_corrections_apply_exactly_and_a_stop_stays_a_stop():
    corrections = {'v_scale': 0.9, 'v_offset': 0.01, 'omega_scale': 1.1, 'omega_offset': -0.02}
    out = robot.apply_velocity_corrections([[0.5, 1.0], [0.0, 0.0], [0.0, 0.5]], corrections)
    np.testing.assert_allclose(out, [[0.46, 1.08], [0.0, 0.0], [0.01, 0.53]], rtol=1e-15)
    scaled = robot.apply_odometry_corrections([[1.0, 0.5, 0.2]], {'translation_scale': 1.02,
                                                                  'rotation_scale': 0.98})
    np.testing.assert_allclose(scaled, [[1.02, 0.51, 0.196]], rtol=1e-15)
    assert robot.decide({'v_scale': robot.Estimate(0.05, 0.001, 0.002),
                         'v_offset': robot.Estimate(0.001, 0.01, 0.002)}, 'auto') == \
        {'v_scale': 1.05}
    # the turn slowdown, as the node takes it off the speed; beyond the node's range: refused
    slowed = robot.apply_velocity_corrections([[0.5, 1.0], [-0.5, -1.0], [0.1, 1.0]],
                                              {'v_scale': 1.0, 'turn_slowdown': 0.25})
    np.testing.assert_array_equal(slowed, [[0.25, 1.0], [-0.25, -1.0], [0.0, 1.0]])
    assert robot.decide({'turn_slowdown': robot.Estimate(0.08, 0.001, 0.005),
                         'v_offset': robot.Estimate(2.0, 0.001, 0.002)}, 'auto') == \
        {'turn_slowdown': 0.08, 'v_offset': 2.0}
    assert robot.decide({'turn_slowdown': robot.Estimate(2.0, 0.001, 0.005)}, 'on') == {}


def _driven(controls, truth, dt, rng):
    """Return the motion of a robot that drives ``controls`` as the corrections ``truth`` say."""
    actual = robot.apply_velocity_corrections(controls, truth)
    return sample_motion_model_velocity(actual, np.zeros((len(controls), 3)), dt,
                                        (0.01, 0.001, 0.01, 0.01, 0.001, 0.001), rng)


def _estimates_within_4_errors(controls, x_t, dt, truth):
    """Estimate the corrections; check each of ``truth`` within 4 standard errors."""
    estimates = robot.estimate_velocity_corrections(controls, x_t, dt)
    for name, value in truth.items():
        estimate = estimates[name]
        expected = value - 1.0 if name.endswith('scale') else value
        assert abs(estimate.value - expected) < Z4 * estimate.stderr, (name, estimate)
    return estimates


def test_velocity_corrections_are_estimated():
    rng = np.random.default_rng(5)
    n, dt = 4000, 0.1
    # forwards and backwards: the speeds spread enough for an offset (SPREAD_FOR_OFFSET); at
    # least 0.1 m/s, so that the slowdown (at most 0.05 m/s) never clamps a speed at 0
    speed = np.where(rng.random(n) < 0.3, -rng.uniform(0.1, 0.3, n), rng.uniform(0.1, 0.6, n))
    controls = np.column_stack([speed, rng.uniform(-1, 1, n)])
    truth = {'v_scale': 0.95, 'v_offset': 0.0, 'omega_scale': 1.08, 'omega_offset': 0.03,
             'turn_slowdown': 0.05}
    x_t = _driven(controls, truth, dt, rng)
    _estimates_within_4_errors(controls, x_t, dt, truth)
    constant = np.column_stack([np.full(n, 0.3), controls[:, 1]])
    assert math.isnan(robot.estimate_velocity_corrections(constant, x_t, dt)['v_offset'].value)
    # a robot that only ever turns in place or drives straight: no slowdown to tell
    apart = controls.copy()
    apart[::2, 0], apart[1::2, 1] = 0.0, 0.0
    assert math.isnan(robot.estimate_velocity_corrections(apart, x_t, dt)['turn_slowdown'].value)


@pytest.mark.parametrize('case', ['floored', 'offset and turns in place'])
def test_the_node_s_own_command_map_is_fitted(case):
    """Where the floor at 0 binds or an offset meets turns in place, a line would be biased."""
    rng = np.random.default_rng(6)
    n, dt = 4000, 0.1
    if case == 'floored':  # slow speeds, fast turns: k |omega| exceeds the speed in a quarter
        controls = np.column_stack([rng.uniform(0.02, 0.3, n), rng.uniform(-2.0, 2.0, n)])
        truth = {'v_scale': 1.0, 'turn_slowdown': 0.1}
    else:  # three in ten commands turn in place, where the offset is all the speed there is
        speed = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.1, 0.6, n))
        controls = np.column_stack([speed, rng.uniform(-1.0, 1.0, n)])
        truth = {'v_scale': 1.0, 'v_offset': 0.03, 'turn_slowdown': 0.1}
    if case == 'floored':
        floored = robot.apply_velocity_corrections(controls, truth)[:, 0] == 0.0
        assert np.count_nonzero(floored) > n // 5
    x_t = _driven(controls, truth, dt, rng)
    estimates = _estimates_within_4_errors(controls, x_t, dt, truth)
    if case == 'floored':  # the speeds spread: an offset is fitted, and found to be none
        assert not estimates['v_offset'].significant, estimates['v_offset']


def test_a_slowdown_the_data_cannot_tell_is_not_reported():
    """Turn rate tied to speed, or every turn on the floor: no slowdown, a sane scale."""
    rng = np.random.default_rng(7)
    n, dt = 3000, 0.1
    speed = rng.uniform(0.001, 0.5, n)  # spread enough for an offset too
    circles = np.column_stack([speed, 2.0 * speed])  # -k |omega| sign(v) is -2 k v: the scale's
    x_t = _driven(circles, {'v_scale': 0.95}, dt, rng)
    estimates = _estimates_within_4_errors(circles, x_t, dt, {'v_scale': 0.95})
    assert math.isnan(estimates['turn_slowdown'].value)
    assert robot.decide(estimates, 'on').keys() <= {'v_scale', 'v_offset', 'omega_scale',
                                                    'omega_offset'}
    # slow drives and fast turns: 0.2 |omega| = 0.4 m/s floors every turn, any k >= 0.1 fits
    floored = np.column_stack([rng.uniform(0.02, 0.1, n), rng.choice([0.0, 2.0, -2.0], n)])
    x_t = _driven(floored, {'turn_slowdown': 0.2}, dt, rng)
    estimates = robot.estimate_velocity_corrections(floored, x_t, dt)
    assert math.isnan(estimates['turn_slowdown'].value), estimates['turn_slowdown']
    assert 'turn_slowdown' not in robot.decide(estimates, 'on')


def test_a_set_fitted_together_is_applied_whole_or_not_at_all():
    estimates = {'v_scale': robot.Estimate(0.5, 0.01, 0.002),
                 'turn_slowdown': robot.Estimate(1.5, 0.01, 0.005),  # beyond the node's range
                 'omega_scale': robot.Estimate(-0.1, 0.001, 0.002)}
    assert robot.decide(estimates, 'auto') == {'omega_scale': 0.9}


def test_the_heavy_tail_diagnostic_finds_gaussian_data_gaussian_and_t_data_heavy():
    """Gaussian intervals: the t's dof runs away and gains nothing; scale-mixed: it gains."""
    alphas = (0.02, 0.005, 0.01, 0.002)
    u, x_prev, x_t = odometry_data(3, 3000, alphas, ev.ReferenceNoise(0.01, 0.005))
    kinds = ev.odometry_kinds(u, np.ones(len(u)))
    everything = np.ones(len(u), bool)
    gaussian = cp.pose_stage(cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True), kinds,
                             everything, {}, robust=False, folds=3)
    tails = gaussian.heavy_tails
    assert tails.dof > 30.0
    assert abs(tails.mean_log_density['all'] - gaussian.heldout.mean_log_density['all']) < 0.01
    # the same intervals with extra reference noise of a random scale per interval (a normal
    # scale mixture with 4 degrees of freedom: heavy-tailed)
    rng = np.random.default_rng(7)
    weight = np.sqrt(4.0 / rng.chisquare(4.0, len(u)))[:, None]
    x_heavy = x_t + rng.standard_normal(x_t.shape) * [0.02, 0.02, 0.01] * weight
    heavy = cp.pose_stage(cp.odometry_pose_problem(u, x_prev, x_heavy, 0.01, True), kinds,
                          everything, {}, robust=False, folds=3)
    tails = heavy.heavy_tails
    assert tails.dof < 30.0
    assert tails.mean_log_density['all'] > heavy.heldout.mean_log_density['all']
    for level in (0.5, 0.9, 0.99):
        fraction, count = tails.coverage['all'][level]
        assert abs(fraction - level) < Z4 * math.sqrt(level * (1 - level) / count)


def test_student_t_data_choose_the_node_t_and_its_clouds_cover_held_out_intervals():
    """Intervals drawn by the node's own Student-t sampler: the calibration picks it back."""
    from motion_model_ros.core.noise import student_t, student_t_dof
    alphas = (0.02, 0.005, 0.01, 0.002)
    rng = np.random.default_rng(21)
    n = 3000
    u, x_prev, _ = odometry_data(3, n, alphas, ev.ReferenceNoise(0.0, 0.0))
    x_t = sample_motion_model_odometry(u, x_prev, alphas, rng, student_t(4.0))
    x_t = _noisy(rng, x_t, ev.ReferenceNoise(0.002, 0.001))
    problem = cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True)
    kinds = ev.odometry_kinds(u, np.ones(n))
    stage = cp.pose_stage(problem, kinds, np.ones(n, bool), {}, robust=False, folds=3)
    dof = student_t_dof(stage.distribution)
    assert dof is not None and 2.5 < dof < 8.0, stage.choice
    assert 'student_t chosen' in stage.choice
    # the written alphas with the node's t cover the intervals at the nominal rate
    judged = ev.judge(problem.observed, problem.mean, problem.covariance(stage.alphas,
                                                                         stage.noise),
                      kinds, None, dof=dof)
    for level in (0.5, 0.9):
        fraction, count = judged.coverage['all'][level]
        # binomial error, plus 2 points for the linearised cloud and the fitted nu
        assert abs(fraction - level) < Z4 * math.sqrt(level * (1 - level) / count) + 0.02
    normal = cp.pose_stage(cp.odometry_pose_problem(*odometry_data(3, n, alphas,
                                                                   ev.ReferenceNoise(
                                                                       0.002, 0.001)),
                                                    0.01, True),
                           kinds, np.ones(n, bool), {}, robust=False, folds=3)
    # Gaussian intervals: the normal, or a t so light it is one
    assert normal.distribution == 'normal' or student_t_dof(normal.distribution) > 30.0


def test_a_fitted_nu_outside_the_node_range_is_clipped_and_the_scale_refitted(monkeypatch):
    alphas = (0.02, 0.005, 0.01, 0.002)
    n = 600
    u, x_prev, x_t = odometry_data(5, n, alphas, ev.ReferenceNoise(0.002, 0.001))
    problem = cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True)
    stage = cp.pose_stage(problem, ev.odometry_kinds(u, np.ones(n)), np.ones(n, bool), {},
                          robust=False, folds=3)
    monkeypatch.setattr(cp, '_fit_student', lambda d2, logdet: (1.5, 1.0))
    stage.heavy_tails.mean_log_density['all'] = stage.heldout.mean_log_density['all'] + 1.0
    covariance = problem.covariance(stage.fit.alphas, stage.fit.noise)
    distribution, factor, reason = cp.choose_distribution(problem, covariance, stage.heldout,
                                                          stage.heavy_tails)
    low = cp.STUDENT_T_DOF_RANGE[0]
    assert distribution == f'student_t:{low!r}' and 'nu 2.1 ' in reason
    # the refitted scale maximises the likelihood at the clipped nu
    residual = problem.residual
    d2, logdet = cp._mahalanobis(residual, covariance)
    scale = factor * (low - 2.0) / low

    def total(s):
        return float(np.sum(cp._student_log_density(d2, logdet, low, s)))

    assert total(scale) >= max(total(scale * 1.01), total(scale / 1.01))


def test_the_nodes_t_is_fitted_on_the_held_out_residuals(monkeypatch):
    """(nu, s) come from each interval's residual under the fold that did not see it."""
    alphas = (0.02, 0.005, 0.01, 0.002)
    n = 600
    rng = np.random.default_rng(8)
    u, x_prev, _ = odometry_data(6, n, alphas, ev.ReferenceNoise(0.0, 0.0))
    x_t = _noisy(rng, sample_motion_model_odometry(u, x_prev, alphas, rng, 'student_t:4'),
                 ev.ReferenceNoise(0.002, 0.001))
    problem = cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True)
    seen = []
    choose = cp.choose_distribution

    def spy(problem, covariance, heldout, tails):
        seen.append(covariance)
        return choose(problem, covariance, heldout, tails)

    monkeypatch.setattr(cp, 'choose_distribution', spy)
    stage = cp.pose_stage(problem, ev.odometry_kinds(u, np.ones(n)), np.ones(n, bool), {},
                          robust=False, folds=3)
    # the covariance handed over is the held-out judgement's (same d2 for every interval)
    d2, _ = cp._mahalanobis(problem.residual, seen[0])
    np.testing.assert_allclose(d2, stage.heldout.d2, rtol=1e-10)
    # in-sample residuals would be another covariance: the full fit's
    in_sample, _ = cp._mahalanobis(problem.residual,
                                   problem.covariance(stage.fit.alphas, stage.fit.noise))
    assert not np.allclose(in_sample, d2, rtol=1e-3)
    # a covariance c times larger gives the same nu and a factor c times smaller (exact but
    # for the bounded searches' tolerances: 1e-7 in log s, 1e-6 in log(nu - 2), which moves
    # log(nu / (nu - 2)) by at most as much; 1e-5 leaves room for Brent's stopping rule)
    _, factor, _ = choose(problem, seen[0], stage.heldout, stage.heavy_tails)
    distribution, doubled, _ = choose(problem, 2.0 * seen[0], stage.heldout, stage.heavy_tails)
    assert distribution.startswith('student_t')
    assert abs(math.log(doubled * 2.0 / factor)) < 1e-5


def test_reference_noise_estimate_is_exact_at_rest_and_finds_a_t_reference():
    """At rest (no model spread) the Gaussian ML noise is closed-form; under the t, nu known."""
    rng = np.random.default_rng(12)
    n = 4000
    noise = ev.ReferenceNoise(0.004, 0.002)
    # at rest both poses' noise adds: sd sqrt(2) sp per axis and sqrt(2) st
    observed = rng.standard_normal((n, 3)) * math.sqrt(2.0) * np.array(
        [noise.position, noise.position, noise.heading])
    mean, model = np.zeros((n, 3)), np.zeros((n, 3, 3))
    found = ev.estimate_reference_noise(observed, mean, model)
    # Gaussian at rest: the covariance is diag(2 sp^2, 2 sp^2, 2 st^2), but the start heading
    # error turns the (zero) motion by nothing: sp^2 = mean(x^2 + y^2) / 4, st^2 = mean(t^2) / 2
    # (Nelder-Mead: 1e-3 in log sigma)
    assert abs(math.log(found.position / math.sqrt(np.mean(observed[:, :2] ** 2) / 2.0))) < 2e-3
    assert abs(math.log(found.heading / math.sqrt(np.mean(observed[:, 2] ** 2) / 2.0))) < 2e-3
    # the node's variance-matched t with 4 degrees of freedom (one mixing variable)
    dof = 4.0
    mixing = np.sqrt((dof - 2.0) / rng.chisquare(dof, n))[:, None]
    heavy = observed * mixing
    found = ev.estimate_reference_noise(heavy, mean, model, dof=dof)

    def negative(log_sigma):
        total = ev.reference_covariance(heavy, ev.ReferenceNoise(*np.exp(log_sigma)))
        return -float(np.sum(ev.student_judge(heavy, mean, total, dof)[1]))

    # standard errors of log sigma from the observed information at the truth
    x0, h = np.log([noise.position, noise.heading]), 1e-3
    hessian = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            e_i, e_j = np.eye(2)[i] * h, np.eye(2)[j] * h
            hessian[i, j] = (negative(x0 + e_i + e_j) - negative(x0 + e_i - e_j)
                             - negative(x0 - e_i + e_j) + negative(x0 - e_i - e_j)) / (4 * h * h)
    se = np.sqrt(np.diag(np.linalg.inv(hessian)))
    assert abs(math.log(found.position / noise.position)) < Z4 * se[0] + 1e-3
    assert abs(math.log(found.heading / noise.heading)) < Z4 * se[1] + 1e-3
    # the Gaussian estimate of the same heavy-tailed data is another (the tails inflate it)
    assert ev.estimate_reference_noise(heavy, mean, model).position > found.position
