"""The autotune's keep / restore rules (fracid_ros.core.autotune), without ROS."""

import math

from fracid_ros.core import autotune
import pytest


def test_a_design_that_misses_a_constraint_ends_with_the_old_gains_kept():
    assert autotune.after_design(True, []) is None
    decision = autotune.after_design(False, ['Ms 1.7 > 1.6', 'overshoot 30 % > 20 %'])
    assert (decision.state, decision.kept, decision.restored) == ('kept', False, False)
    assert decision.reason == 'the design misses a constraint, old gains kept: Ms 1.7 > 1.6; overshoot 30 % > 20 %'


@pytest.mark.parametrize('measured, predicted, tolerance, goes_on', [
    (1.0, 1.0, 0.5, True),
    (1.5, 1.0, 0.5, True),              # the upper end of [1/1.5, 1.5]
    (1.0 / 1.5, 1.0, 0.5, True),        # the lower end
    (1.51, 1.0, 0.5, False),
    (0.66, 1.0, 0.5, False),
    (11.0, 1.0, 0.5, False),            # the TRMS's second autotune: mispredicted 11-fold
    (1.0, 0.0, 0.5, False),             # no prediction to compare with
    (math.nan, 1.0, 0.5, False),
    (11.0, 1.0, 0.0, True),             # tolerance 0: no check
])
def test_the_old_gains_must_measure_as_predicted_for_new_gains_to_be_tried(measured, predicted, tolerance,
                                                                           goes_on):
    decision = autotune.after_old_verification(measured, predicted, tolerance)
    assert (decision is None) == goes_on
    if decision is not None:
        assert (decision.state, decision.kept, decision.restored) == ('kept', False, False)
        assert 'the model does not describe the running loops' in decision.reason
        assert 'new gains not tried, old gains kept' in decision.reason


def test_the_ratio_is_none_without_a_usable_prediction():
    assert autotune.prediction_ratio(2.0, 4.0) == 0.5
    assert autotune.prediction_ratio(2.0, 0.0) is None
    assert autotune.prediction_ratio(2.0, math.inf) is None
    assert autotune.prediction_ratio(math.nan, 1.0) is None


def test_an_aborted_verification_restores_the_old_gains_with_the_reason():
    decision = autotune.after_aborted_verification('at t = 3 s, y1 = 2 is +1 from its predicted response')
    assert (decision.state, decision.kept, decision.restored) == ('restored', False, True)
    assert decision.reason.startswith('the verification of the new gains was aborted: at t = 3 s')


@pytest.mark.parametrize('new, finite, old, improvement, ms, ms_max, state, words', [
    (0.5, True, 1.0, 0.0, 1.5, 1.6, 'applied', ['measured IAE 0.5 < 1 of the old gains', 'new gains kept']),
    (1.0, True, 1.0, 0.0, 1.5, 1.6, 'restored', ['measured IAE 1 not below 1 (old gains 1)']),
    (0.95, True, 1.0, 0.1, 1.5, 1.6, 'restored', ['not below 0.9']),
    (0.5, False, 1.0, 0.0, 1.5, 1.6, 'restored', ['measured IAE 0.5 not below 1']),
    (0.5, True, 1.0, 0.0, 1.7, 1.6, 'restored', ['Ms 1.700 > ms_max 1.6']),
    (2.0, True, 1.0, 0.0, 1.7, 1.6, 'restored', ['not below', 'Ms 1.700 > ms_max 1.6', 'old gains restored']),
])
def test_the_new_gains_stay_only_when_they_measure_better_within_the_ms_limit(new, finite, old, improvement, ms,
                                                                              ms_max, state, words):
    decision = autotune.after_new_verification(new, finite, old, improvement, ms, ms_max)
    assert decision.state == state
    assert decision.kept == (state == 'applied') and decision.restored == (state == 'restored')
    for word in words:
        assert word in decision.reason, decision.reason


def test_new_gains_kept_outside_their_prediction_stay_with_that_said():
    # measured better than the old gains, but 1.82 times their own prediction
    decision = autotune.after_new_verification(0.5447, True, 0.5589, 0.0, 2.384, 2.5, predicted=0.3,
                                               tolerance=0.5)
    assert (decision.state, decision.kept, decision.restored) == ('applied', True, False)
    assert decision.reason.startswith('measured IAE 0.5447 < 0.5589 of the old gains')
    assert 'they measured 1.82 times their predicted IAE 0.3, outside [1/1.5, 1.5]' in decision.reason
    assert 'may not hold on the plant' in decision.reason
    # within the tolerance (the TRMS run of 2026-12-23: 1.45 times), or without one, nothing is added
    for predicted, tolerance in ((0.3753, 0.5), (0.3, 0.0), (None, 0.5)):
        quiet = autotune.after_new_verification(0.5447, True, 0.5589, 0.0, 2.384, 2.5, predicted=predicted,
                                                tolerance=tolerance)
        assert quiet.reason.endswith('new gains kept'), quiet.reason
    # restored gains are restored for their own reasons
    restored = autotune.after_new_verification(0.7, True, 0.5589, 0.0, 2.384, 2.5, predicted=0.3, tolerance=0.5)
    assert restored.restored and 'but they measured' not in restored.reason


def test_a_decision_is_one_of_the_three_end_states():
    with pytest.raises(ValueError, match='applied, kept or restored'):
        autotune.Decision('failed', False, False, '')
    with pytest.raises(ValueError, match='cannot be kept and restored'):
        autotune.Decision('applied', True, True, '')
