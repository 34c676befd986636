"""Arming as data (ROS-free): the force gate of a managed (lifecycle) node and its disarm ramp.

The plant interfaces and the controller are ROS 2 lifecycle nodes (``docs/running_a_test.md``): configured and
**inactive**, sensors stream and the controller runs its law in *shadow* (it publishes what it would command on
``controller/shadow_command`` and sends zero force); **activate** = *arm* (the force goes through);
**deactivate** = *disarm*: the force is ramped linearly to zero over ``disarm_ramp_s``, then the node is in
shadow again.  :class:`ArmGate` is that gate, stepped once per sample.

Ramp, sample by sample: with ``N = round(disarm_ramp_s * sample_rate)`` samples, the ``j``-th sample after the
disarm (``j = 1, 2, ...``) passes the force times ``max(0, 1 - j / N)``; the ``N``-th is the first at zero force
(``N = 0``: zero at once).  The controller scales its live (saturated) command, so ``command_j = shadow_j *
factor_j`` on the topics.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The gate's modes (the controller's status ``mode`` adds ``SAFE_HOLD`` from its own safety state).
SHADOW = "shadow"
ARMED = "armed"
DISARMING = "disarming"
SAFE_HOLD = "safe_hold"
MODES = (SHADOW, ARMED, DISARMING, SAFE_HOLD)

#: Default and range of ``disarm_ramp_s`` (s), the parameter row of every managed node.
DISARM_RAMP_DEFAULT_S = 0.5
DISARM_RAMP_RANGE_S = (0.0, 60.0)


def ramp_samples(disarm_ramp_s: float, sample_rate_hz: float) -> int:
    """Samples of the disarm ramp: ``round(disarm_ramp_s * sample_rate)`` (>= 0)."""
    if disarm_ramp_s < 0 or sample_rate_hz <= 0:
        raise ValueError(f"disarm_ramp_s = {disarm_ramp_s!r} (>= 0) at sample_rate = {sample_rate_hz!r} Hz (> 0)")
    return max(0, round(float(disarm_ramp_s) * float(sample_rate_hz)))


def ramp_factor(j: int, n: int) -> float:
    """The force factor of the ``j``-th sample (1-based) after a disarm with an ``n``-sample ramp."""
    if n <= 0:
        return 0.0
    return max(0.0, 1.0 - j / n)


@dataclass
class ArmEvents:
    """Sample indices of the first armed and the first disarmed command (``None``: not yet): the ``sample`` given to
    :meth:`ArmGate.step` (the plant's sample index -- the DAQ's in bridge and DAQ mode), else the gate's own count
    of its steps (0-based).  The ``armed_at_sample`` / ``disarmed_at_sample`` of every summary are these."""

    armed_at_sample: int | None = None
    disarmed_at_sample: int | None = None


class ArmGate:
    """Force gate of one node: :meth:`arm`, :meth:`disarm`, and :meth:`step` once per sample for the factor
    (1 armed, 0 in shadow, the ramp while disarming).  Starts in shadow."""

    def __init__(self, ramp_n: int) -> None:
        if ramp_n < 0:
            raise ValueError(f"ramp_n = {ramp_n}: expected >= 0 samples")
        self.ramp_n = int(ramp_n)
        self.mode = SHADOW
        self._j = 0
        self.samples = 0  # samples stepped so far
        self.events = ArmEvents()
        self._pending_arm = self._pending_disarm = False

    @property
    def passing(self) -> bool:
        """Some force goes through (armed or disarming)."""
        return self.mode in (ARMED, DISARMING)

    def arm(self) -> None:
        """Arm: from the next sample on the force goes through (a ramp in progress is ended)."""
        self.mode = ARMED
        self._j = 0
        self._pending_arm = True

    def disarm(self) -> None:
        """Disarm: ramp to zero from the next sample (already in shadow: nothing to ramp)."""
        if self.mode == ARMED:
            self.mode = DISARMING
            self._j = 0
            self._pending_disarm = True

    def stop(self, sample: int) -> None:
        """Zero force at once from ``sample`` on (the run's end, no frame left to ramp on): back in shadow; while
        force was passing (armed at a step before), ``sample`` is the first disarmed one (unless a disarm came
        earlier)."""
        if self.passing and self.events.armed_at_sample is not None and self.events.disarmed_at_sample is None:
            self.events.disarmed_at_sample = int(sample)
        self.mode = SHADOW
        self._pending_arm = self._pending_disarm = False

    def step(self, sample: int | None = None) -> float:
        """The factor of this sample (``sample``: its index, recorded in :attr:`events`; ``None``: the gate's own
        count); advances the ramp and records the first armed/disarmed sample."""
        k = self.samples if sample is None else int(sample)
        self.samples += 1
        if self._pending_arm:
            self._pending_arm = False
            if self.events.armed_at_sample is None:
                self.events.armed_at_sample = k
        if self.mode == ARMED:
            return 1.0
        if self.mode == SHADOW:
            return 0.0
        self._j += 1
        if self._pending_disarm:
            self._pending_disarm = False
            if self.events.disarmed_at_sample is None:
                self.events.disarmed_at_sample = k
        f = ramp_factor(self._j, self.ramp_n)
        if f <= 0.0:
            self.mode = SHADOW
        return f
