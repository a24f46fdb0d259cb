"""The decisions of a leased trial (relay_pid.trial), without ROS."""

import pytest
from relay_pid.trial import LEASE_PARAMETER
from relay_pid.trial import TrialLease
from relay_pid.trial import TrialRefused

SHIPPED = {'loop1.kp': 1.0, 'loop1.ki': 0.0, 'loop1.setpoint': 1.0, LEASE_PARAMETER: 0.0}


def test_a_trial_opens_with_its_first_change_and_remembers_the_values_before_it():
    trial = TrialLease()
    line = trial.changed(SHIPPED, ['loop1.kp', LEASE_PARAMETER], 5.0, now=100.0)
    assert trial.open and trial.deadline == 105.0
    assert 'loop1.kp' in line and '5 s' in line
    # a later change of the same name keeps the value from before the trial
    trial.changed({**SHIPPED, 'loop1.kp': 2.0}, ['loop1.kp', 'loop1.ki', LEASE_PARAMETER], 5.0, now=101.0)
    assert trial.saved == {'loop1.kp': 1.0, 'loop1.ki': 0.0}
    # a change without the lease during the trial is remembered too
    trial.changed({**SHIPPED, 'loop1.kp': 3.0}, ['loop1.setpoint'], None, now=102.0)
    assert trial.saved == {'loop1.kp': 1.0, 'loop1.ki': 0.0, 'loop1.setpoint': 1.0}
    assert trial.deadline == 106.0          # the renewal at 101 s, not the change at 102 s


def test_the_lease_runs_out_and_every_remembered_value_goes_back_once():
    trial = TrialLease()
    trial.changed(SHIPPED, ['loop1.kp', LEASE_PARAMETER], 2.0, now=0.0)
    assert trial.expired(1.999) is None
    assert trial.expired(2.0) == {'loop1.kp': 1.0}
    assert not trial.open
    assert trial.expired(10.0) is None
    assert 'ran out' in trial.restored and 'loop1.kp' in trial.restored


def test_renewals_keep_the_trial_and_zero_closes_it_with_the_values_kept():
    trial = TrialLease()
    trial.changed(SHIPPED, ['loop1.kp', LEASE_PARAMETER], 2.0, now=0.0)
    for now in (1.5, 3.0, 4.5):
        trial.check([LEASE_PARAMETER], 2.0)
        trial.changed(SHIPPED, [LEASE_PARAMETER], 2.0, now=now)
        assert trial.expired(now + 1.9) is None
    line = trial.changed(SHIPPED, [LEASE_PARAMETER], 0.0, now=5.0)
    assert 'closed' in line and 'loop1.kp' in line
    assert not trial.open and trial.expired(1e9) is None


def test_a_renewal_with_no_trial_open_is_refused_with_the_reason():
    trial = TrialLease()
    with pytest.raises(TrialRefused, match='none is open'):
        trial.check([LEASE_PARAMETER], 1.0)
    trial.changed(SHIPPED, ['loop1.kp', LEASE_PARAMETER], 1.0, now=0.0)
    trial.expired(5.0)
    with pytest.raises(TrialRefused, match='ran out without a renewal and loop1.kp went back'):
        trial.check([LEASE_PARAMETER], 1.0)
    # opening again (with a change) and closing when nothing is open are fine
    trial.check(['loop1.kp', LEASE_PARAMETER], 1.0)
    trial.check([LEASE_PARAMETER], 0.0)
    assert trial.changed(SHIPPED, [LEASE_PARAMETER], 0.0, now=6.0) == ''


def test_changes_outside_a_trial_are_not_remembered():
    trial = TrialLease()
    assert trial.changed(SHIPPED, ['loop1.kp'], None, now=0.0) == ''
    assert not trial.open and trial.saved == {}


def test_a_lease_ended_early_with_a_tiny_renewal_restores_at_once():
    trial = TrialLease()
    trial.changed(SHIPPED, ['loop1.kp', LEASE_PARAMETER], 10.0, now=0.0)
    trial.changed(SHIPPED, [LEASE_PARAMETER], 1e-3, now=3.0)
    assert trial.expired(3.001) == {'loop1.kp': 1.0}


@pytest.mark.parametrize('lease', [float('inf'), float('nan')])
def test_a_lease_that_is_not_finite_is_refused_with_the_value(lease):
    with pytest.raises(ValueError, match=r'trial.lease must be finite, got (inf|nan)'):
        TrialLease().changed(SHIPPED, ['loop1.kp', LEASE_PARAMETER], lease, now=0.0)
