"""
Calibration of the alphas: recovery, honest uncertainty, coverage, systematic errors, robustness.

Synthetic intervals are drawn from the package's own samplers with known alphas, so the fit
must recover them; every tolerance is derived from a reported standard error or a binomial
standard error, never tuned.
"""

import math
import time

import numpy as np
import pytest
from scipy import stats

from motion_model_ros import calibration as cal
from motion_model_ros.core.odometry_model import (log_motion_model_odometry,
                                                  sample_motion_model_odometry)
from motion_model_ros.engine import MotionPredictor, PredictorConfig
from motion_model_ros.core.velocity_model import (log_motion_model_velocity,
                                                  sample_motion_model_velocity)

ODOMETRY_SETTINGS = [(0.05, 0.01, 0.02, 0.005), (0.2, 0.001, 0.005, 0.05)]
VELOCITY_SETTINGS = [(0.05, 0.01, 0.02, 0.1, 0.01, 0.02), (0.01, 0.05, 0.1, 0.02, 0.05, 0.005)]
Z4 = 4.0  # a 4-sigma deviation has probability 6e-5 per alpha: no flaky failures


def random_poses(rng, n):
    return np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                            rng.uniform(-math.pi, math.pi, n)])


def odometry_intervals(n, alphas, distribution, rng, turn_fraction=0.3):
    """Odometry controls (driving, reversing, turning in place) and sampled true motions."""
    prev = random_poses(rng, n)
    trans = rng.uniform(0.05, 0.5, n)
    turn = rng.random(n) < turn_fraction
    trans[turn] = rng.uniform(0.0, 0.005, np.count_nonzero(turn))
    rot1 = np.where(turn, 0.0, rng.normal(0.0, 0.2, n))
    rot1 = np.where(~turn & (rng.random(n) < 0.1), rot1 + math.pi, rot1)  # reversing
    rot2 = np.where(turn, rng.uniform(-1.0, 1.0, n), rng.normal(0.0, 0.2, n))
    heading = prev[:, 2] + rot1
    now = np.column_stack([prev[:, 0] + trans * np.cos(heading),
                           prev[:, 1] + trans * np.sin(heading), heading + rot2])
    u = np.stack([prev, now], axis=1)
    x_prev = random_poses(rng, n)
    x_t = sample_motion_model_odometry(u, x_prev, alphas, rng, distribution)
    return u, x_prev, x_t


def velocity_intervals(n, alphas, distribution, rng, dt=0.1, turn_fraction=0.2):
    v = rng.uniform(-0.2, 0.8, n)
    omega = rng.uniform(-1.0, 1.0, n)
    v[rng.random(n) < turn_fraction] = 0.0
    u = np.column_stack([v, omega])
    x_prev = random_poses(rng, n)
    x_t = sample_motion_model_velocity(u, x_prev, dt, alphas, rng, distribution)
    return u, x_prev, x_t


def problem_for(model, n, alphas, distribution, seed):
    rng = np.random.default_rng(seed)
    if model == 'odometry':
        return cal.odometry_problem(*odometry_intervals(n, alphas, distribution, rng))
    u, x_prev, x_t = velocity_intervals(n, alphas, distribution, rng)
    return cal.velocity_problem(u, 0.1, x_prev, x_t)


# --- the likelihood is the core's density --------------------------------------------------

def test_odometry_likelihood_is_the_core_density_and_adds_the_reversed_preimage():
    rng = np.random.default_rng(1)
    alphas = ODOMETRY_SETTINGS[0]
    for distribution in ('normal', 'triangular'):
        u, x_prev, x_t = odometry_intervals(4000, alphas, distribution, rng)
        problem = cal.odometry_problem(u, x_prev, x_t)
        ours = cal.interval_log_likelihood(problem, alphas, distribution)
        core = log_motion_model_odometry(x_t, u, x_prev, alphas, distribution,
                                         variance_from='control', min_translation=0.01)
        control_trans = np.hypot(*(u[:, 1, :2] - u[:, 0, :2]).T)
        reference_trans = np.hypot(*(x_t[:, :2] - x_prev[:, :2]).T)
        # driving: the reversed preimage is pi away in rot1 and rot2, and the core's density is
        # the sampler's (once the truth moved more than min_translation: below it the core
        # takes rot1_hat = 0, the sampler does not)
        driving = (control_trans > 0.05) & (reference_trans > 0.01)
        assert np.count_nonzero(driving) > 2000
        same = np.isclose(ours[driving], core[driving], rtol=1e-9, atol=1e-9)
        assert np.mean(same) > 0.995  # a rare draw reverses even when driving
        # turning in place, the sampler's trans_hat < 0 half the time: both the calibration's
        # likelihood and the core's exact density ('control') add the reversed preimage
        turning = control_trans < 0.01
        assert np.all(np.isfinite(ours)) and np.min(ours[turning]) > -50.0
        np.testing.assert_allclose(core[turning], ours[turning], rtol=1e-9, atol=1e-9)


def test_velocity_likelihood_is_the_core_density():
    rng = np.random.default_rng(2)
    alphas = VELOCITY_SETTINGS[0]
    for distribution in ('normal', 'triangular'):
        u, x_prev, x_t = velocity_intervals(3000, alphas, distribution, rng)
        problem = cal.velocity_problem(u, 0.1, x_prev, x_t)
        np.testing.assert_allclose(cal.interval_log_likelihood(problem, alphas, distribution),
                                   log_motion_model_velocity(x_t, u, x_prev, 0.1, alphas,
                                                             distribution), atol=1e-9)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('robust', [False, True])
def test_analytic_gradient_matches_finite_differences(distribution, robust):
    problem = problem_for('odometry', 500, ODOMETRY_SETTINGS[0], distribution, seed=3)
    objective = cal._Objective(problem, distribution, robust)
    theta = np.log(np.array(ODOMETRY_SETTINGS[0]) * 1.3)
    if robust:
        theta = np.append(theta, -4.0)
    value, gradient = objective(theta)
    h = 1e-6
    numeric = [(objective(theta + h * e)[0] - objective(theta - h * e)[0]) / (2 * h)
               for e in np.eye(theta.size)]
    np.testing.assert_allclose(gradient, numeric, rtol=1e-4, atol=1e-7)


# --- recovery and honest uncertainty -------------------------------------------------------

@pytest.mark.parametrize('model,alphas', [('odometry', a) for a in ODOMETRY_SETTINGS]
                         + [('velocity', a) for a in VELOCITY_SETTINGS])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_fit_recovers_alphas_with_error_shrinking_as_predicted(model, alphas, distribution):
    """
    Within 4 reported standard errors at n and 4n; the errors shrink as predicted.

    Normal noise is a regular model: the information grows like n, standard errors halve at
    4n. Triangular noise is not (the density vanishes linearly at the support's edge, the
    Fisher information diverges logarithmically, the estimate converges like
    1/sqrt(n log n)), so its errors shrink at least as fast; the observed information, which
    the interval uses, follows that.
    """
    errors = {}
    for n in (1500, 6000):
        fit = cal.fit_alphas(problem_for(model, n, alphas, distribution, seed=n), distribution)
        se = fit.standard_errors()
        assert not np.any(fit.at_bound)
        z = (np.log(fit.alphas) - np.log(alphas)) / se
        assert np.all(np.abs(z) < Z4), (n, fit.alphas, se, z)
        errors[n] = se
        assert fit.converged and fit.agreeing_starts >= 2
    # information grows linearly with n: standard errors halve at 4n (to within the
    # sampling variation of the observed information, well under 25 %)
    ratio = errors[1500] / errors[6000]
    if distribution == 'normal':
        assert np.all((ratio > 1.5) & (ratio < 2.5)), ratio
    else:
        assert np.all(ratio > 1.5), ratio


@pytest.mark.parametrize('model,distribution', [('odometry', 'normal'),
                                                ('velocity', 'triangular')])
def test_reported_intervals_cover_the_truth_at_the_stated_rate(model, distribution):
    """40 repetitions: 95 % and 68 % intervals contain the true alphas about that often."""
    alphas = ODOMETRY_SETTINGS[0] if model == 'odometry' else VELOCITY_SETTINGS[0]
    repetitions = 40
    inside95, inside68 = [], []
    for repetition in range(repetitions):
        fit = cal.fit_alphas(problem_for(model, 600, alphas, distribution, 100 + repetition),
                             distribution)
        low, high = fit.interval(0.95)
        inside95.append((low <= alphas) & (np.array(alphas) <= high))
        low, high = fit.interval(0.6827)
        inside68.append((low <= alphas) & (np.array(alphas) <= high))
    inside95, inside68 = np.array(inside95), np.array(inside68)
    # binomial tolerance, 3 standard errors of a rate over the 40 repetitions (the alphas of
    # one repetition are correlated, so 40 and not 40 p independent trials)
    for rate, inside in ((0.95, inside95), (0.6827, inside68)):
        tolerance = 3.0 * math.sqrt(rate * (1.0 - rate) / repetitions)
        pooled = float(np.mean(inside))
        assert abs(pooled - rate) <= tolerance, (rate, pooled, np.mean(inside, axis=0))
    per_alpha = np.sum(inside95, axis=0)
    assert np.all(per_alpha >= stats.binom.ppf(1e-4, repetitions, 0.95)), per_alpha


def test_alpha_of_zero_hits_the_bound_with_an_upper_limit():
    alphas = (0.05, 0.0, 0.02, 0.005)
    problem = problem_for('odometry', 3000, alphas, 'normal', seed=7)
    fit = cal.fit_alphas(problem, 'normal')
    assert fit.at_bound[1] and not np.any(fit.at_bound[[0, 2, 3]])
    low, high = fit.interval(0.95)
    assert low[1] == 0.0 and cal.ALPHA_MIN < high[1] < 1e-3
    assert fit.alphas_object().alpha2 == 0.0


# --- clouds cover the truth ----------------------------------------------------------------

@pytest.mark.parametrize('model,distribution', [('odometry', 'normal'),
                                                ('odometry', 'triangular'),
                                                ('velocity', 'normal')])
def test_fitted_clouds_cover_held_out_truths(model, distribution):
    """90 % regions contain 90 +- 3 % of held-out truths; 3 points >= 3 binomial SE at n=1000."""
    held_out = 1000
    assert 3.0 * math.sqrt(0.9 * 0.1 / held_out) <= 0.03
    alphas = ODOMETRY_SETTINGS[0] if model == 'odometry' else VELOCITY_SETTINGS[0]
    train = problem_for(model, 4000, alphas, distribution, seed=11)
    test = problem_for(model, held_out, alphas, distribution, seed=12)
    fit = cal.fit_alphas(train, distribution, uncertainty=False)
    statistic = cal.noise_statistic(test, fit.alphas)
    for level in (0.5, 0.9, 0.99):
        inside = float(np.mean(statistic <= cal.region_threshold(distribution, level)))
        tolerance = max(3.0 * math.sqrt(level * (1 - level) / held_out), 0.01)
        assert abs(inside - level) <= max(tolerance, 0.03 if level == 0.9 else 0), \
            (level, inside)


# --- robustness ----------------------------------------------------------------------------

def test_outliers_are_detected_and_do_not_drag_the_fit():
    alphas = ODOMETRY_SETTINGS[0]
    rng = np.random.default_rng(21)
    u, x_prev, x_t = odometry_intervals(3000, alphas, 'normal', rng)
    kidnapped = rng.choice(3000, 30, replace=False)
    x_t = x_t.copy()
    x_t[kidnapped, :2] += rng.uniform(-2.0, 2.0, (30, 2))  # wheel slip / kidnapping
    x_t[kidnapped, 2] = rng.uniform(-math.pi, math.pi, 30)
    problem = cal.odometry_problem(u, x_prev, x_t)
    robust = cal.fit_alphas(problem, 'normal', robust=True)
    plain = cal.fit_alphas(problem, 'normal', robust=False)
    z = (np.log(robust.alphas) - np.log(alphas)) / robust.standard_errors()
    assert np.all(np.abs(z) < Z4), z
    assert set(kidnapped) <= set(np.flatnonzero(robust.outliers))
    assert np.count_nonzero(robust.outliers) <= 30 + 10
    z_plain = (np.log(plain.alphas) - np.log(alphas)) / plain.standard_errors()
    assert np.max(np.abs(z_plain)) > Z4  # without the outlier component the fit is dragged


def test_fit_is_fast_for_1e5_intervals():
    problem = problem_for('odometry', 100_000, ODOMETRY_SETTINGS[0], 'normal', seed=31)
    began = time.perf_counter()
    fit = cal.fit_alphas(problem, 'normal')
    seconds = time.perf_counter() - began
    print(f'fit of 1e5 odometry intervals: {seconds:.2f} s, {fit.evaluations} evaluations')
    assert seconds < 30.0  # typically 2 to 5 s on a shared core
    z = (np.log(fit.alphas) - np.log(ODOMETRY_SETTINGS[0])) / fit.standard_errors()
    assert np.all(np.abs(z) < Z4)


# --- intervals are cut like the node -------------------------------------------------------

def wiggly_odometry(n=3000, rate=50.0, seed=5):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    v = 0.3 * (np.sin(0.3 * t) > -0.3) * (1 + 0.2 * rng.standard_normal(n))
    omega = 0.8 * np.sin(0.11 * t) + 0.1 * rng.standard_normal(n)
    poses = np.zeros((n, 3))
    for k in range(1, n):
        th = poses[k - 1, 2] + 0.5 * omega[k] / rate
        poses[k] = poses[k - 1] + [v[k] / rate * math.cos(th), v[k] / rate * math.sin(th),
                                   omega[k] / rate]
    return t + 1000.0, poses


def test_odometry_intervals_match_the_node_gates():
    stamps, poses = wiggly_odometry()
    poses[1500:, :2] += 5.0  # an odometry reset: a jump the node re-anchors on
    predictor = MotionPredictor(PredictorConfig(num_particles=1, random_seed=1))
    updates = []
    for stamp, pose in zip(stamps, poses):
        updates += predictor.handle_odometry(stamp, *pose).update_stamps
    first, last, jumps = cal.odometry_gate_intervals(cal.PoseStream(stamps, poses))
    np.testing.assert_array_equal(stamps[last], updates)
    assert jumps == 1 and np.all(first[1:] >= last[:-1])


def test_velocity_intervals_match_the_node_grid():
    rng = np.random.default_rng(6)
    stamps = 1000.0 + np.cumsum(rng.uniform(0.02, 0.3, 300))
    commands = np.column_stack([rng.uniform(0, 0.5, 300), rng.uniform(-1, 1, 300)])
    commands[100:120] = 0.0
    stamps[200:] += 2.0  # a gap longer than the command timeout
    predictor = MotionPredictor(PredictorConfig(model='velocity', num_particles=1,
                                                random_seed=1))
    updates = []
    for stamp, (v, omega) in zip(stamps, commands):
        updates += predictor.handle_command(stamp, v, omega).update_stamps
    updates += predictor.advance(stamps[-1] + 1.0).update_stamps
    grid = cal.velocity_grid_intervals(cal.VelocityStream(stamps, commands))
    # the node's first update covers the partial interval from the first command to the
    # first grid time, which the calibration leaves out (it is shorter than the period)
    assert updates[0] == pytest.approx(math.floor(stamps[0] * 10) / 10 + 0.1)
    np.testing.assert_allclose(grid.end[grid.moving], updates[1:], atol=1e-9)


# --- alignment ------------------------------------------------------------------------------

def test_se2_interpolation_is_exact_on_arcs_and_reports_gaps():
    t = np.linspace(0.0, 10.0, 11)
    radius, rate = 2.0, 0.3
    poses = np.column_stack([radius * np.sin(rate * t), radius * (1 - np.cos(rate * t)),
                             rate * t])
    stream = cal.PoseStream(np.delete(t, 6), np.delete(poses, 6, axis=0))
    query = np.array([-1.0, 0.5, 5.5, 6.0, 9.75, 10.0, 11.0])
    out, code = cal.interpolate_poses(stream, query, max_gap=2.5)
    expected = np.column_stack([radius * np.sin(rate * query),
                                radius * (1 - np.cos(rate * query)),
                                cal.wrap_angle(rate * query)])
    assert list(code) == [1, 0, 0, 0, 0, 0, 1]
    np.testing.assert_allclose(out[code == 0], expected[code == 0], atol=1e-12)
    _, code = cal.interpolate_poses(stream, query, max_gap=1.5)
    assert list(code) == [1, 0, 2, 2, 0, 0, 1]


def test_time_offset_is_estimated():
    stamps, poses = wiggly_odometry()
    reference = cal.PoseStream(stamps + 0.12, poses)  # the reference is stamped 0.12 s late
    delta = cal.se2_relative(poses[:-1], poses[1:])
    rate = np.diff(stamps)
    velocity = np.column_stack([delta[:, 0] / rate, delta[:, 2] / rate])
    tau, correlation = cal.estimate_time_offset(0.5 * (stamps[1:] + stamps[:-1]), velocity,
                                                reference)
    assert abs(tau - 0.12) < 0.005 and correlation > 0.9


# --- systematic errors ---------------------------------------------------------------------

def biased_recording(seed=8, scale=1.03, rotation_scale=0.98, heading_offset=0.04,
                     lever_arm=(0.05, -0.02), jitter=2e-4, rate=20.0):
    """
    Simulate odometry and a biased reference: drives, arcs, turns in place and pauses.

    The true motion is ``scale`` x the odometry's translation and ``rotation_scale`` x its
    rotation; the reference sees a point at ``lever_arm`` (m) with a heading offset (rad) and
    position jitter (m).
    """
    rng = np.random.default_rng(seed)
    segments = []
    for _ in range(60):
        kind = rng.integers(4)
        duration = rng.uniform(2.0, 6.0)
        if kind == 0:
            segments.append((duration, rng.uniform(0.2, 0.5), 0.0))
        elif kind == 1:
            segments.append((duration, rng.uniform(0.2, 0.4), rng.uniform(-0.8, 0.8)))
        elif kind == 2:
            segments.append((duration, 0.0, rng.choice([-1, 1]) * rng.uniform(0.5, 1.0)))
        else:
            segments.append((1.0, 0.0, 0.0))
    v = np.concatenate([np.full(int(d * rate), s) for d, s, _ in segments])
    w = np.concatenate([np.full(int(d * rate), o) for d, _, o in segments])
    n = v.size
    ds = v / rate * (1 + 0.01 * rng.standard_normal(n))
    dth = w / rate + 0.002 * rng.standard_normal(n) * (np.abs(w) + 0.1 * np.abs(v) > 0)
    truth = np.zeros((n + 1, 3))
    odom = np.zeros((n + 1, 3))
    for k in range(n):
        for poses, d, a in ((truth, ds[k] * scale, dth[k] * rotation_scale),
                            (odom, ds[k], dth[k])):
            mid = poses[k, 2] + 0.5 * a
            poses[k + 1] = poses[k] + [d * math.cos(mid), d * math.sin(mid), a]
    c, s = np.cos(truth[:, 2]), np.sin(truth[:, 2])
    reference = np.column_stack([truth[:, 0] + c * lever_arm[0] - s * lever_arm[1],
                                 truth[:, 1] + s * lever_arm[0] + c * lever_arm[1],
                                 truth[:, 2] + heading_offset])
    reference[:, :2] += jitter * rng.standard_normal((n + 1, 2))
    t = 100.0 + np.arange(n + 1) / rate
    return cal.PoseStream(t, odom), cal.PoseStream(t, reference)


def test_injected_scale_heading_offset_and_lever_arm_are_detected_and_estimated():
    odom, reference = biased_recording()
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    found = result.systematic
    for estimate, truth in ((found.translation_scale, 0.03), (found.rotation_scale, -0.02),
                            (found.heading_offset, 0.04), (found.lever_arm_x, 0.05),
                            (found.lever_arm_y, -0.02)):
        assert estimate.significant
        assert abs(estimate.value - truth) < Z4 * estimate.stderr, (estimate, truth)
    assert found.lever_arm_significant
    # the reference artefacts were corrected before the fit; nothing significant is left
    assert {'heading_offset', 'lever_arm_x', 'lever_arm_y'} <= set(result.corrections)
    after = result.systematic_after
    assert not after.heading_offset.significant and not after.lever_arm_significant
    report = result.summary()
    assert 'SIGNIFICANT' in report and 'lever arm' in report


def test_clean_recording_reports_no_systematic_error():
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    found = result.systematic
    assert not any(e.significant for e in (found.translation_scale, found.rotation_scale,
                                           found.heading_offset))
    assert not found.lever_arm_significant
    assert set(result.corrections) == {'time_offset'}


def test_near_standstill_velocity_intervals_are_dropped_and_counted():
    """Sub-mm jitter on tiny motions gives log-densities near -1e6; they must not be fitted."""
    rng = np.random.default_rng(9)
    alphas = VELOCITY_SETTINGS[0]
    dt, n = 0.1, 3000
    commands = np.column_stack([rng.uniform(0.1, 0.6, n), rng.uniform(-0.8, 0.8, n)])
    creeping = np.zeros(n, bool)
    creeping[1000:1300] = True  # a creeping command: almost no motion
    commands[creeping] = [1e-4, 0.0]
    commands[2000:2200] = 0.0  # standing still: the node applies no update
    stamps = 50.0 + np.arange(n) * dt
    poses = np.zeros((n + 1, 3))
    for k in range(n):
        poses[k + 1] = sample_motion_model_velocity(commands[k], poses[k:k + 1], dt, alphas,
                                                    rng)[0]
    jittered = poses.copy()
    jittered[:, :2] += 3e-4 * rng.standard_normal((n + 1, 2))
    reference = cal.PoseStream(np.append(stamps, stamps[-1] + dt), jittered)
    settings = cal.CalibrationSettings(folds=2, reference_correction='off')
    result = cal.calibrate_velocity(cal.VelocityStream(stamps, commands), reference, settings)
    assert result.dropped['standing_still'] >= 195
    assert result.dropped['ill_conditioned'] >= 290
    assert 0.1e-3 < result.reference_jitter < 0.6e-3
    assert result.fit.model_log_likelihood / result.fit.n_intervals > -100.0
    floored = cal.calibrate_velocity(cal.VelocityStream(stamps, commands), reference,
                                     cal.CalibrationSettings(folds=2, ill_conditioned='floor',
                                                             reference_correction='off'))
    assert 'ill_conditioned' not in floored.dropped
    assert floored.notes['ill_conditioned'] >= 290
    assert np.count_nonzero(floored.fit.outliers) >= 250  # floored by the outlier component


def test_parameter_yaml_has_the_node_names():
    yaml = pytest.importorskip('yaml')
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    text = cal.parameter_yaml([result], write_settings=True)
    parameters = yaml.safe_load(text)['/**']['ros__parameters']
    assert parameters['model'] == 'odometry'
    odometry = dict(parameters['odometry'])
    assert odometry.pop('min_translation') == 0.01 and odometry.pop('fold_reverse') is True
    config = PredictorConfig(update_min_d=parameters['update_min_d'],
                             update_min_a=parameters['update_min_a'],
                             distribution=parameters['noise']['distribution'],
                             odometry_alphas=cal.OdometryAlphas(**odometry))
    config.validate()
