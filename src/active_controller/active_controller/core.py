"""ROS-free safety supervisor of the active controller: sample parsing, plausibility, stamps, stale sensors,
fault recovery, actuator saturation fed back, bumpless controller switching.

Nothing here imports rclpy; the node (:mod:`active_controller.node`) only translates messages and parameters.
The numerics live in :mod:`hybrid_common.discretisation` (discretisation) and :mod:`active_controller.validation`,
:mod:`active_controller.discrete_controller` and :mod:`active_controller.anti_windup`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hybrid_common.discretisation import check_method, check_period
from hybrid_common.plant import Controller

from active_controller.discrete_controller import DiscreteController
from active_controller.plausibility import (
    FAULT_IMPLAUSIBLE_RATE,
    FAULT_IMPLAUSIBLE_VALUE,
    Limits,
    PlausibilityCheck,
)
from active_controller.sensor_truth import TRUTH_FAULTS, SensorTruth, TruthSettings
from active_controller.validation import PlantContext, Validation, validate_controller

RUNNING = "running"
SAFE_HOLD = "safe_hold"

# Reasons a sensor sample is refused (keys of ControlCore.counts, together with 'stale' and 'rejected_K').
FAULT_WRONG_LENGTH = "wrong_length"
#: The event of an exact repeat of the last answered sample (the lock-step start handshake): answered again with the
#: same command, not a new sample (the node publishes the command, no monitoring, no sample counted).
EVENT_REPEAT = "repeat answered"
FAULT_DUPLICATE_NAME = "duplicate_name"
FAULT_UNKNOWN_NAME = "unknown_name"
FAULT_MISSING_NAME = "missing_name"
FAULT_NON_FINITE = "non_finite"
FAULT_STAMP_BACKWARDS = "stamp_backwards"
#: A stamp too far ahead of the previous valid one for the time that passed on the receiving clock.
FAULT_STAMP_FUTURE = "stamp_future"
#: A command the controller cannot give: non-finite, or story forces beyond WINDUP_RATIO times the capacity.
FAULT_OVERFLOW = "overflow"
#: Malformed messages (the ``malformed`` status key sums these).
MALFORMED_REASONS = (FAULT_WRONG_LENGTH, FAULT_DUPLICATE_NAME, FAULT_UNKNOWN_NAME, FAULT_MISSING_NAME,
                     FAULT_NON_FINITE)
#: Every fault of a sample (zero force for that sample, counted; the ``faults`` status key sums these).
FAULT_REASONS = (*MALFORMED_REASONS, FAULT_STAMP_BACKWARDS, FAULT_STAMP_FUTURE, FAULT_IMPLAUSIBLE_VALUE,
                 FAULT_IMPLAUSIBLE_RATE, FAULT_OVERFLOW, *TRUTH_FAULTS)
#: Requested story forces beyond this multiple of the actuators' capacity are an ``overflow`` fault.
WINDUP_RATIO = 100.0


# ----------------------------------------------------------------------------------------------
# Safety supervisor and the complete controller core
# ----------------------------------------------------------------------------------------------


class SampleError(ValueError):
    """A malformed sensor sample; ``reason`` is one of :data:`FAULT_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def parse_sample(names: Sequence[str], values: Sequence[float], expected: Sequence[str]) -> np.ndarray:
    """Measurement vector ``y`` in ``expected`` order from a (names, values) pair, or raise :class:`SampleError`.

    The names may come in any order but must be exactly the expected set, each once.
    """
    if len(values) == len(names) and names == expected:  # fast path: the plant's own order (lists), no copies
        y = np.array(values, dtype=float)
        if np.logical_and.reduce(np.isfinite(y)):  # .all() without its Python wrapper (once per sample)
            return y
    names = list(names)
    vals = np.asarray(list(values), dtype=float) if len(values) else np.zeros(0)
    if len(vals) != len(names):
        raise SampleError(FAULT_WRONG_LENGTH, f"{len(names)} names but {len(vals)} values")
    if len(set(names)) != len(names):
        dups = sorted({n for n in names if names.count(n) > 1})
        raise SampleError(FAULT_DUPLICATE_NAME, f"names listed more than once: {dups}")
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise SampleError(FAULT_UNKNOWN_NAME, f"unknown signal names {unknown}; expected {list(expected)}")
    missing = [n for n in expected if n not in names]
    if missing:
        raise SampleError(FAULT_MISSING_NAME, f"missing signal names {missing}")
    if not np.all(np.isfinite(vals)):
        bad = [n for n, v in zip(names, vals) if not math.isfinite(v)]
        raise SampleError(FAULT_NON_FINITE, f"NaN or inf in {bad}")
    index = {n: i for i, n in enumerate(names)}
    return vals[[index[n] for n in expected]]


ActuatorMap = Callable[[np.ndarray], Any]
"""Maps floor forces ``u`` (N, model input order) to the actuator commands (saturated device forces)."""


@dataclass
class StepResult:
    """Answer to one sensor sample.

    ``ok`` is False for a rejected sample (``reason`` says why, ``u`` is zero = safe).  ``u`` are the floor
    forces the controller requests (N, model input order), ``actuators`` whatever the actuator map returned
    for ``u`` (None without a map), ``events`` human-readable notes (resumption, switch, ...).
    """

    ok: bool
    u: np.ndarray
    reason: str = ""
    actuators: Any = None
    events: list[str] = field(default_factory=list)


ActuatorFeedback = Callable[[Any], tuple[np.ndarray, float]]
"""Maps the actuator map's result to ``(applied floor forces u_a (N, model input order), overload)`` with
``overload`` the largest requested story force over its capacity
(:func:`active_controller.plausibility.story_force_capacity`)."""


@dataclass(frozen=True)
class PreparedController:
    """A validated controller ready to be switched to (:meth:`ControlCore.prepare`, off the hot path): installing it
    (:meth:`ControlCore.install`) only swaps references."""

    K: Controller
    T: float
    method: str
    plant: PlantContext
    validation: Validation
    controller: DiscreteController


def prepare_controller(K: Controller, T: float, method: str, plant: PlantContext, require_stable_controller: bool,
                       anti_windup: bool) -> PreparedController | Validation:
    """Validate ``K`` with ``plant`` at sample period ``T`` (s) and discretise it (``method``): the
    :class:`PreparedController`, or the refusing :class:`Validation` (:meth:`ControlCore.prepare`; a pure function,
    also run in :mod:`active_controller.off_hot_path`'s worker process)."""
    v = validate_controller(K, plant, T, method, require_stable_controller=require_stable_controller)
    if not v.ok:
        return v
    assert v.discrete is not None  # an accepted controller (v.ok) carries its discretisation
    return PreparedController(K, float(T), str(method).lower(), plant, v,
                              DiscreteController(v.discrete, anti_windup))  # gain computed here


class ControlCore:
    """Digital controller with safety supervision, bumpless controller switching and the actuator map.

    States: ``safe_hold`` (before the first valid sample and while sensors are stale: zero force) and ``running``.
    A faulty sample (malformed, implausible by ``limits``, a stamp out of order) is answered with zero force,
    counted under its reason and never enters the controller state (``stamp_future``: a stamp whose lead over the
    receiving clock, ``stamp - now``, exceeds the largest lead of the valid samples so far by more than
    ``future_stamp_periods`` sample periods; it does not become the reference of the next stamps, while a burst of
    late samples with gaps, which never leads, is accepted): an isolated fault leaves the state as it
    was, so the next commands are those of the controller run on the samples without the faulty one; after
    ``fault_reset_samples`` consecutive faults the state is reset to zero at the next valid sample (it was not
    advanced over the episode).  Sensors are stale when no valid sample arrived for ``stale_timeout`` seconds
    (default 5 sample periods); on the next valid sample the controller state is reset to zero, because it was not
    advanced with the measurements of the gap and would otherwise start from a state that does not match the
    structure.  After a stale period a stamp earlier than the last one is accepted (plant restart).  The last
    answered sample again (its stamp; a lock-step plant's start handshake repeats sample 0 until its answer
    arrives) is answered with the command already given, the state not advanced twice (``repeats_answered``, or
    ``repeated_stamp`` when the values differ); an older stamp is a fault.

    Saturation is fed back (``anti_windup``): the state update uses the applied floor forces from ``feedback``
    (:func:`active_controller.anti_windup.conditioning_gain`).  A command that is not finite, or whose story forces
    exceed ``WINDUP_RATIO`` times the capacity, is an ``overflow`` fault: zero force and the state reset.

    ``now`` arguments are the receiving clock (s); ``stamp`` is the sample time (s) from the message.
    """

    def __init__(self, plant: PlantContext, K: Controller, sample_period: float, method: str = "zoh",
                 stale_timeout: float | None = None, design_id: str = "", actuator_map: ActuatorMap | None = None,
                 blend_steps: int = 50, inputs: Sequence[str] | None = None,
                 outputs: Sequence[str] | None = None, require_stable_controller: bool = False,
                 limits: Limits | None = None, feedback: ActuatorFeedback | None = None,
                 anti_windup: bool = True, fault_reset_samples: int = 5, future_stamp_periods: float = 10.0) -> None:
        self.require_stable_controller = bool(require_stable_controller)
        v = validate_controller(K, plant, sample_period, method, inputs, outputs,
                                require_stable_controller=self.require_stable_controller)
        if not v.ok:
            raise ValueError(f"controller {design_id!r} rejected: {v.reason}")
        self.plant = plant
        self._sensor_names = list(plant.model.sensor_names)  # the same model for every later plant context
        self.K = K
        self.method = check_method(method)
        self.T = check_period(sample_period)
        self.stale_timeout = float(stale_timeout) if stale_timeout is not None else 5.0 * self.T
        self.design_id = design_id
        self.actuator_map = actuator_map
        self.feedback = feedback
        self.blend_steps = int(blend_steps)
        self.fault_reset_samples = int(fault_reset_samples)
        self.future_stamp_periods = float(future_stamp_periods)
        self.anti_windup = bool(anti_windup)
        self.validation = v
        assert v.discrete is not None  # an accepted controller (v.ok) carries its discretisation
        self.controller = DiscreteController(v.discrete, self.anti_windup)
        self.plausibility: PlausibilityCheck | None = None
        self.set_limits(limits)
        self.truth: SensorTruth | None = None
        self._truth_stamp = math.inf  # stamp of the last sample the sensor-truth detectors saw (s)
        self.state = SAFE_HOLD
        self.hold_reason = "waiting for the first valid sensor sample"
        self.counts: dict[str, int] = {r: 0 for r in FAULT_REASONS}
        self.counts.update({"stale": 0, "rejected_K": 0, "valid": 0, "repeated_stamp": 0, "repeats_answered": 0,
                            "saturated": 0,
                            "state_reset": 0})
        self.last_u = np.zeros(plant.nu)
        self._zero_u = np.zeros(plant.nu)
        self.last_stamp: float | None = None
        self.last_valid_now: float | None = None
        self.last_y: np.ndarray | None = None
        self.last_reason = ""
        self.faults_in_row = 0
        self._pending: tuple[DiscreteController, str] | None = None
        self._deferred: tuple[DiscreteController, np.ndarray, np.ndarray, np.ndarray | None] | None = None
        self._defer = False
        self._period_ema: float | None = None
        self._n_periods = 0
        self._lead_ref: float | None = None  # largest (stamp - receiving clock) of the valid samples, s

    # --- configuration ------------------------------------------------------------------------

    def set_limits(self, limits: Limits | None) -> None:
        """Plausibility limits (model sensor order), or ``None`` to accept any finite sample."""
        if limits is not None and list(limits.names) != self._sensor_names:
            raise ValueError(f"plausibility limits for {list(limits.names)}, but the sensors are {self._sensor_names}")
        self.plausibility = PlausibilityCheck(limits) if limits is not None else None

    def set_truth(self, settings: TruthSettings | None, restart: bool = True) -> None:
        """Sensor-truth detectors (:mod:`active_controller.sensor_truth`, model sensor order), ``None``: off.  With
        ``restart`` they start from a fresh stream (a latched consistency fault is cleared); without, the running
        detectors keep what they saw and take the new thresholds (a new controller or new limits)."""
        if settings is not None and list(settings.names) != self._sensor_names:
            raise ValueError(f"sensor checks for {list(settings.names)}, but the sensors are {self._sensor_names}")
        if settings is None:
            self.truth = None
        elif restart or self.truth is None or self.truth.settings.pairs != settings.pairs:
            self.truth = SensorTruth(settings)
        else:
            self.truth.settings = settings

    def set_anti_windup(self, on: bool) -> None:
        """Feed the saturation back into the state update (or not) from the next sample on."""
        self.complete()
        self.anti_windup = bool(on)
        self.controller.set_anti_windup(self.anti_windup)
        if self._pending is not None:
            self._pending[0].set_anti_windup(self.anti_windup)

    # --- controller changes -----------------------------------------------------------------

    def prepare(self, K: Controller, sample_period: float | None = None, method: str | None = None,
                plant: PlantContext | None = None) -> PreparedController | Validation:
        """Validate and discretise a new controller (and/or rate, discretisation, plant ``p``) without touching the
        running one: the expensive part of a switch, safe to run off the hot path (it only reads the settings).
        Returns the :class:`PreparedController` or the refusing :class:`Validation`."""
        return prepare_controller(K, self.T if sample_period is None else sample_period,
                                  self.method if method is None else method, self.plant if plant is None else plant,
                                  self.require_stable_controller, self.anti_windup)

    def install(self, prepared: PreparedController, design_id: str | None = None) -> None:
        """Switch to a prepared controller bumplessly at the next sample (reference swaps only: the hot path's
        cost of a switch)."""
        self.complete()
        self.plant = prepared.plant
        self.K, self.T, self.method = prepared.K, prepared.T, prepared.method
        self.validation = prepared.validation
        prepared.controller.set_anti_windup(self.anti_windup)
        # the design id is the running one's from the swap on (the status names what runs)
        self._pending = (prepared.controller, self.design_id if design_id is None else design_id)

    def propose(self, K: Controller, sample_period: float | None = None, method: str | None = None,
                design_id: str | None = None, plant: PlantContext | None = None) -> Validation:
        """Validate a new controller (and/or rate, discretisation, plant ``p``); on success switch bumplessly
        at the next sample (:meth:`prepare` then :meth:`install`).  ``plant`` (the model at a new design's ``p``)
        replaces the validation plant only when the controller is accepted with it.

        On rejection the running controller is kept and ``counts['rejected_K']`` is incremented.
        """
        prepared = self.prepare(K, sample_period, method, plant)
        if isinstance(prepared, Validation):
            self.counts["rejected_K"] += 1
            return prepared
        self.install(prepared, design_id)
        return prepared.validation

    def _apply_pending(self, y: np.ndarray, events: list[str]) -> None:
        if self._pending is None:
            return
        new, did = self._pending
        self._pending = None
        self.design_id = did
        system = new.system
        if self.state == RUNNING:
            res = new.initialise_bumpless(y, self.last_u, self.blend_steps)
            events.append(f"switched to controller {did!r} ({system.method}, T={system.T:g} s) bumplessly"
                          + (f" (residual {res:.3g} faded over {self.blend_steps} samples)" if res > 0 else ""))
        else:
            events.append(f"switched to controller {did!r} ({system.method}, T={system.T:g} s) from zero state")
        self.controller = new

    # --- samples ------------------------------------------------------------------------------

    def _zero(self) -> np.ndarray:
        return np.zeros(self.plant.nu)

    def _map(self, u: np.ndarray) -> Any:
        return self.actuator_map(u) if self.actuator_map is not None else None

    def fault(self, reason: str, detail: str = "") -> StepResult:
        """Count a fault and answer with zero force (the controller state is not touched)."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self.last_reason = f"{reason}: {detail}" if detail else reason
        self.faults_in_row += 1
        u = self._zero()
        return StepResult(False, u, self.last_reason, self._map(u))

    def _reset_state(self, why: str, events: list[str]) -> None:
        self.controller.reset()
        self.counts["state_reset"] += 1
        events.append(f"controller state reset to zero: {why}")

    def complete(self) -> None:
        """The state update of the last sample answered with ``defer_advance`` (a no-op otherwise); every method
        that reads or changes the controller state calls it first."""
        pending = self._deferred
        if pending is not None:
            self._deferred = None
            ctrl, y, u, u_applied = pending
            ctrl.advance(y, u, u_applied)

    def on_sample(self, names: Sequence[str], values: Sequence[float], stamp: float, now: float,
                  defer_advance: bool = False) -> StepResult:
        """Answer one sensor sample (``stamp`` s) received at ``now`` (s).  With ``defer_advance`` the controller
        state update ``xc[k+1] = ...`` waits for :meth:`complete` (call it once the command is out: the command
        only needs ``xc[k]``, so the update is off the sample-to-command path; same numbers either way)."""
        self.complete()
        self._defer = defer_advance
        try:
            y = parse_sample(names, values, self._sensor_names)
        except SampleError as exc:
            return self.fault(exc.reason, exc.detail)
        stamp = float(stamp)
        if not math.isfinite(stamp):
            return self.fault(FAULT_NON_FINITE, f"stamp {stamp!r}")
        check = self.plausibility
        if check is not None:
            bad = check.check(y, None, 0.0)
            if bad is not None:
                return self.fault(*bad)
        events: list[str] = []
        gap_stale = (self.state == RUNNING and self.last_valid_now is not None
                     and now - self.last_valid_now > self.stale_timeout)
        resuming = self.state == SAFE_HOLD and self.last_valid_now is not None
        fresh = resuming or gap_stale
        if self.last_stamp is not None and not fresh:
            if stamp < self.last_stamp:
                return self.fault(FAULT_STAMP_BACKWARDS, f"stamp {stamp:.9f} s before previous {self.last_stamp:.9f} s")
            if stamp == self.last_stamp:
                # The last answered sample again: answer with the command already given, no state update.  The
                # very same sample (values too; a lock-step plant repeats sample 0 until its answer arrives, the
                # start handshake) is counted ``repeats_answered``; another sample with that stamp
                # ``repeated_stamp``.  An older stamp stays a fault (zero force, stamp_backwards).
                exact = self.last_y is not None and np.array_equal(y, self.last_y)
                self.counts["repeats_answered" if exact else "repeated_stamp"] += 1
                return StepResult(True, self.last_u.copy(), "", self._map(self.last_u),
                                  [EVENT_REPEAT if exact else "repeated stamp"])
            assert self._lead_ref is not None  # set with last_stamp by every valid sample
            ahead = stamp - now - self._lead_ref
            if ahead > self.future_stamp_periods * self.T:
                return self.fault(FAULT_STAMP_FUTURE, f"stamp {stamp:.9f} s is {ahead:.6g} s further ahead of the "
                                  f"receiving clock than any valid sample so far (more than "
                                  f"{self.future_stamp_periods:g} sample periods)")
            if check is not None and self.last_y is not None:
                # its values passed check.check(y, None, 0.0) above: the rate part is what is left to check
                bad = check.check_rate(y, self.last_y, max(stamp - self.last_stamp, self.T))
                if bad is not None:
                    return self.fault(*bad)
        truth = self.truth
        if truth is not None:  # fed every plausible sample in stamp order, also while it holds a fault
            if stamp - self._truth_stamp > self.stale_timeout:  # a new stream after a gap in the samples: what
                truth.reset()  # came before it says nothing about it (faulty samples are no gap: a latch holds)
            self._truth_stamp = stamp
            bad = truth.update(y, stamp)
            if bad is not None:
                return self.fault(*bad)
        if gap_stale:
            self.counts["stale"] += 1
        if fresh:
            assert self.last_valid_now is not None  # both ways of being fresh need a previous valid sample
            gap = now - self.last_valid_now
            self._reset_state(f"sensors resumed after {gap:.3f} s without valid samples (the state was not advanced "
                              "during the gap and would not match the structure)", events)
            self._period_ema, self._n_periods = None, 0
        elif self.faults_in_row >= self.fault_reset_samples:
            self._reset_state(f"{self.faults_in_row} consecutive faulty samples (last: {self.last_reason})", events)
        elif self.last_stamp is not None and self.faults_in_row == 0:
            dt = stamp - self.last_stamp
            self._period_ema = dt if self._period_ema is None else 0.9 * self._period_ema + 0.1 * dt
            self._n_periods += 1
        if self.state == SAFE_HOLD and self.last_valid_now is None:
            events.append("first valid sensor sample: running")
        self._apply_pending(y, events)
        self.faults_in_row = 0
        self.state = RUNNING
        self.hold_reason = ""
        self.last_stamp = stamp
        self.last_valid_now = now
        lead = stamp - now
        if fresh or self._lead_ref is None or lead > self._lead_ref:
            self._lead_ref = lead
        self.last_y = y
        return self._command(y, events)

    def _command(self, y: np.ndarray, events: list[str]) -> StepResult:
        """The command for an accepted sample ``y``, then the state update with the applied forces."""
        ctrl = self.controller
        u = ctrl.output(y)
        if not np.logical_and.reduce(np.isfinite(u)):  # .all(), without its Python wrapper
            ctrl.reset()
            self.last_u = self._zero_u
            return self.fault(FAULT_OVERFLOW, "non-finite command; controller state reset to zero")
        act = self._map(u)
        u_applied = None
        if self.feedback is not None:
            u_applied, overload = self.feedback(act)
            if overload > WINDUP_RATIO:
                ctrl.reset()
                self.last_u = self._zero_u
                return self.fault(FAULT_OVERFLOW, f"requested story force {overload:.3g} times the actuator capacity "
                                                  f"(> {WINDUP_RATIO:g}); controller state reset to zero")
            if overload > 1.0:
                self.counts["saturated"] += 1
        if self._defer:
            self._deferred = (ctrl, y, u, u_applied)
        else:
            ctrl.advance(y, u, u_applied)
        self.last_u = u
        self.counts["valid"] += 1
        return StepResult(True, u, "", act, events)

    def check_stale(self, now: float) -> bool:
        """True (and state ``safe_hold``, zero force) if no valid sample arrived for ``stale_timeout`` s."""
        self.complete()
        if self.last_valid_now is None:
            return True
        if self.state == RUNNING and now - self.last_valid_now > self.stale_timeout:
            self.state = SAFE_HOLD
            self.hold_reason = (f"stale sensors: no valid sample for {now - self.last_valid_now:.3f} s "
                                f"(> stale_timeout {self.stale_timeout:g} s)")
            self.counts["stale"] += 1
            self.last_u = self._zero()
        return self.state == SAFE_HOLD

    def zero_command(self) -> StepResult:
        """The safe command: zero floor forces through the actuator map."""
        u = self._zero()
        return StepResult(True, u, "safe_hold", self._map(u))

    def period_mismatch(self, tolerance: float = 0.2, min_samples: int = 20) -> str | None:
        """A warning if the measured inter-sample period differs from ``T`` by more than ``tolerance``."""
        if self._period_ema is None or self._n_periods < min_samples:
            return None
        if abs(self._period_ema - self.T) > tolerance * self.T:
            return (f"measured sensor period {self._period_ema:.6g} s differs from the discretisation period "
                    f"{self.T:.6g} s (sample_rate {1.0 / self.T:g} Hz) by more than {tolerance:.0%}")
        return None

    def rate_disagreement(self, rate: float, tolerance: float = 0.2, min_samples: int = 20) -> str | None:
        """Why ``rate`` (Hz) disagrees with the sensor rate measured from the stamps by more than ``tolerance``
        (fraction of the measured rate), or ``None`` (also while fewer than ``min_samples`` periods are measured)."""
        if self._period_ema is None or self._n_periods < min_samples or self._period_ema <= 0:
            return None
        measured = 1.0 / self._period_ema
        if abs(float(rate) - measured) > tolerance * measured:
            return (f"sample_rate {float(rate):g} Hz disagrees with the measured sensor rate {measured:.6g} Hz "
                    f"(period {self._period_ema:.6g} s, smoothed over {self._n_periods} samples) by more than "
                    f"{tolerance:.0%}")
        return None

    @property
    def measured_period(self) -> float | None:
        """Smoothed inter-sample period of the sensor stamps (s), None before two consecutive valid samples."""
        return self._period_ema
