"""
The autotune's decisions: which gains stay on the plant after each measurement, and why.

The tuner's ``autotune`` (``fracid_ros.tuner_node``) runs an experiment, designs on the model,
measures the running (old) gains on a step sequence, tries the new ones on the same sequence
and keeps what measures better.  The node does the waiting and the talking to relay_pid; every
decision is here, as a pure function of what was measured, so that each rule is tested on its
own:

1. :func:`after_design`: a design that misses a constraint ends the autotune, old gains kept;
2. :func:`after_old_verification`: the old gains' measured IAE must match the model's
   prediction within a tolerance, else the model does not describe the loops and nothing is
   tried (old gains kept);
3. :func:`after_aborted_verification`: the new gains left their predicted response by more
   than the abort bound: the old gains go back at once;
4. :func:`after_new_verification`: the new gains stay when their measured total IAE is below
   ``(1 - improvement_min)`` times the old gains' and every Ms is within ``ms_max``; otherwise
   the old gains go back.  New gains that stay although they measured outside the prediction
   tolerance of their own predicted IAE stay with that said: the model did not describe them,
   so neither their predicted response nor their Ms on the model is known to hold.

A :class:`Decision` says the end state (``tuning_status``'s ``applied``, ``kept`` or
``restored``), whether the new gains are on the plant and whether the old ones were put back;
None means: go on to the next stage.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

__all__ = ['Decision', 'after_aborted_verification', 'after_design', 'after_new_verification',
           'after_old_verification', 'prediction_ratio']


@dataclass(frozen=True)
class Decision:
    """How an autotune ends: ``state`` (applied, kept, restored), the gains on the plant, why."""

    state: str
    kept: bool
    restored: bool
    reason: str

    def __post_init__(self) -> None:
        if self.state not in ('applied', 'kept', 'restored'):
            raise ValueError(f"Decision.state must be applied, kept or restored; got {self.state!r}")
        if self.kept and self.restored:
            raise ValueError('Decision: the new gains cannot be kept and restored')


def after_design(ok: bool, reasons) -> Decision | None:
    """The design's verdict: None (go on) when it meets every constraint."""
    if ok:
        return None
    return Decision('kept', False, False,
                    'the design misses a constraint, old gains kept: ' + '; '.join(reasons))


def prediction_ratio(measured: float, predicted: float) -> float | None:
    """Measured over predicted total IAE; None when the prediction is not positive or not finite."""
    if not (math.isfinite(predicted) and predicted > 0.0 and math.isfinite(measured)):
        return None
    return measured / predicted


def after_old_verification(measured: float, predicted: float, tolerance: float) -> Decision | None:
    """
    The old gains measured: None (go on) when ``measured / predicted`` lies in
    ``[1 / (1 + tolerance), 1 + tolerance]``, or ``tolerance`` is 0 (no check).
    """
    if not tolerance:
        return None
    ratio = prediction_ratio(measured, predicted)
    if ratio is not None and 1.0 / (1.0 + tolerance) <= ratio <= 1.0 + tolerance:
        return None
    shown = 'n/a' if ratio is None else f'{ratio:.3g}'
    return Decision('kept', False, False,
                    f'the model does not describe the running loops: their measured IAE {measured:.4g} is '
                    f'{shown} times the predicted {predicted:.4g}, outside [1/{1 + tolerance:g}, '
                    f'{1 + tolerance:g}] (autotune.prediction_tolerance): new gains not tried, old gains kept')


def after_aborted_verification(why: str) -> Decision:
    """The new gains' verification was aborted (``why``): the old gains went back."""
    return Decision('restored', False, True,
                    f'the verification of the new gains was aborted: {why}: old gains restored')


def after_new_verification(new_iae: float, new_finite: bool, old_iae: float, improvement_min: float,
                           ms: float, ms_max: float, predicted: float | None = None,
                           tolerance: float = 0.0) -> Decision:
    """
    The new gains measured: kept (``applied``) when finite, below ``(1 - improvement_min)`` times
    the old IAE, and with the largest Ms ``ms`` within ``ms_max``; else restored, with each reason.

    With the new gains' ``predicted`` IAE and a ``tolerance`` (``autotune.prediction_tolerance``),
    kept gains whose measured IAE lies outside ``[1 / (1 + tolerance), 1 + tolerance]`` times the
    prediction are still kept (they measured better), and the reason says that the model did not
    describe them.  (On the TRMS, kept gains measured 1.45 and 1.48 times their prediction: inside
    the default tolerance of 0.5, the same band that decides whether the old loops are described.)
    """
    bound = (1.0 - improvement_min) * old_iae
    why = []
    if not (new_finite and new_iae < bound):
        why.append(f'measured IAE {new_iae:.4g} not below {bound:.4g} (old gains {old_iae:.4g})')
    if ms > ms_max:
        why.append(f'Ms {ms:.3f} > ms_max {ms_max:g}')
    if why:
        return Decision('restored', False, True, '; '.join(why) + ': old gains restored')
    reason = (f'measured IAE {new_iae:.4g} < {old_iae:.4g} of the old gains, Ms {ms:.3f} <= {ms_max:g}: '
              'new gains kept')
    ratio = None if predicted is None else prediction_ratio(new_iae, predicted)
    if tolerance and predicted is not None and (ratio is None
                                                or not 1.0 / (1.0 + tolerance) <= ratio <= 1.0 + tolerance):
        shown = 'n/a' if ratio is None else f'{ratio:.3g}'
        reason += (f'; but they measured {shown} times their predicted IAE {predicted:.4g}, outside '
                   f'[1/{1 + tolerance:g}, {1 + tolerance:g}] (autotune.prediction_tolerance): the model does '
                   f'not describe the new loops, and their Ms {ms:.3f} on it may not hold on the plant')
    return Decision('applied', True, False, reason)
