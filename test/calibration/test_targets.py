"""Issue 16's targets as scripts/evaluate_real_logs.py judges them (exact values)."""

from evaluate_real_logs import target_checks


def _verdicts(checks):
    return [(target.split(':')[0].split(' (')[0], met) for target, _, met in checks]


def test_a_miss_is_not_rounded_into_the_tolerance():
    # MRCLAM robot 1's driving intervals: 44.35 % of the 50 % region rounds to 44, 5.65 short
    checks = target_checks(3806, 3807, {'driving': (3581, 0.4435, 0.9363)},
                           {'driving': (14.27, 13.87)})
    assert _verdicts(checks) == [('intervals used >= 90 %', True), ('driving', False),
                                 ('log-likelihood above Nav2 on every kind', True)]
    assert checks[1][1] == '44.4 / 93.6 % (s.e. 0.8 / 0.5)'


def test_the_tolerances_hold_at_their_bounds():
    coverage = {'driving': (100, 0.45, 0.95), 'turning': (20, 0.60, 0.80),
                'still': (30, 0.40, 1.00)}
    assert all(met for _, _, met in target_checks(9, 10, coverage, {}))
    coverage['driving'] = (20, 11 / 20, 17 / 20)  # 55.000000000000007 and 85 %
    assert all(met for _, _, met in target_checks(9, 10, coverage, {}))
    coverage['driving'] = (20, 0.5501, 0.85)
    assert not target_checks(9, 10, coverage, {})[1][2]
    coverage['driving'] = (100, 0.45, 0.95)
    coverage['still'] = (30, 0.40, 0.7999)
    assert [met for _, _, met in target_checks(9, 10, coverage, {})] == [True, True, True,
                                                                         False, True]


def test_too_few_used_intervals_and_a_lower_likelihood_fail():
    checks = target_checks(89, 100, {}, {'driving': (6.0, 5.0), 'still': (15.16, 15.23)})
    assert [met for _, _, met in checks] == [False, False]
    assert checks[-1][1] == 'no: still 15.16 vs 15.23'


def test_a_kind_with_a_handful_of_intervals_is_not_judged():
    checks = target_checks(10, 10, {'turning': (4, 0.0, 0.0)}, {})
    assert [target for target, _, _ in checks] == ['intervals used >= 90 %',
                                                   'log-likelihood above Nav2 on every kind']
