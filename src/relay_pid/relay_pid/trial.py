"""
A leased trial of parameter values: what a remote tuner changes goes back unless it is confirmed.

A tuner that tries new gains on a live rig changes relay_pid's parameters, measures, and then
keeps or restores them.  If the tuner dies in between (a crash, SIGKILL, a lost host), the trial
values would stay on the plant for good.  With a lease, the tuner opens a *trial* by setting
``trial.lease`` (seconds of wall time) together with its first change; relay_pid remembers the
value every parameter had before the trial touched it, the tuner renews the lease while it works
and closes the trial with ``trial.lease = 0`` (the values stay).  When no renewal comes within
the lease, relay_pid sets the remembered values back by itself.

This module holds the decisions only (no ROS): :class:`TrialLease` is fed the parameter changes
and the steady-clock time, and says what to restore.
"""

from dataclasses import dataclass
from dataclasses import field
import math

__all__ = ['LEASE_PARAMETER', 'TrialLease', 'TrialRefused']

#: The parameter that opens (> 0 with other changes), renews (> 0 alone) and closes (0) a trial.
LEASE_PARAMETER = 'trial.lease'


class TrialRefused(ValueError):
    """A lease renewal with no trial open (it expired, and the values went back)."""


@dataclass
class TrialLease:
    """
    The open trial, if any: the pre-trial values and the deadline (steady-clock seconds).

    ``saved`` maps each parameter the trial changed to its value before the trial; ``restored``
    holds the reason of the last expiry, for the answer to a late renewal.
    """

    saved: dict = field(default_factory=dict)
    deadline: float | None = None
    lease: float = 0.0
    restored: str = ''

    @property
    def open(self) -> bool:
        """True while a trial is open."""
        return self.deadline is not None

    def check(self, names, lease):
        """
        Refuse a change before it is applied: a renewal (``lease`` > 0, no other name) needs a trial.

        ``names``: the parameters of the call; ``lease``: the value of ``trial.lease`` in it, None
        when it is not in the call.

        :raises TrialRefused: with the reason, the last expiry's when there was one.
        """
        others = [n for n in names if n != LEASE_PARAMETER]
        if lease is None or lease <= 0.0 or others or self.open:
            return
        why = f'; {self.restored}' if self.restored else ''
        raise TrialRefused(f'{LEASE_PARAMETER} = {lease:g} renews a trial, but none is open{why}')

    def changed(self, old_values, names, lease, now):
        """
        Take a change that was applied: open, renew, extend or close the trial.

        ``old_values``: every parameter's value before the change; ``names``: the parameters set;
        ``lease``: ``trial.lease`` in the call (None when absent); ``now``: steady-clock seconds.
        Returns a line for the log, or '' when nothing about the trial changed.
        """
        others = [n for n in names if n != LEASE_PARAMETER]
        if lease is not None and lease <= 0.0:
            if not self.open:
                return ''
            kept = ', '.join(sorted(self.saved))
            self._close()
            return f'trial closed by its owner: the values stay ({kept or "nothing changed"})'
        line = ''
        if lease is not None and not math.isfinite(lease):
            raise ValueError(f'{LEASE_PARAMETER} must be finite, got {lease!r}')
        if lease is not None and not self.open and others:
            self.saved, self.lease, self.deadline, self.restored = {}, lease, now + lease, ''
            line = f'trial opened: {", ".join(sorted(others))} go back unless the lease of {lease:g} s is renewed'
        elif lease is not None and self.open:
            self.lease, self.deadline = lease, now + lease
        if self.open:
            for name in others:
                self.saved.setdefault(name, old_values[name])
        return line

    def expired(self, now):
        """
        The pre-trial values to set back when the lease ran out at ``now``, else None.

        The trial is closed by this call; the reason is kept for the answer to a late renewal.
        """
        if not self.open or now < self.deadline:
            return None
        saved = dict(self.saved)
        self.restored = (f'the lease of {self.lease:g} s ran out without a renewal and '
                         f'{", ".join(sorted(saved)) or "nothing"} went back to the values before the trial')
        self._close()
        return saved

    def _close(self):
        self.saved, self.deadline = {}, None
