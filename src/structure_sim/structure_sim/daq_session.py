"""The phases of a bridge run, frame by frame (ROS-free): check, tare, run (:class:`DaqSession`).

With ``pretest`` the bridge starts in the *check* phase once it is ready (its subscribers matched): for
``check_s`` seconds of frames it answers each with zero force and keeps them; then :mod:`.pretest`'s checks run.
A failed check *refuses* the run (no force is ever commanded; :attr:`DaqSession.refused` says why).  Otherwise
the *tare* phase follows: ``tare_s`` seconds more at rest, zero force; the mean of each channel is the offset
subtracted from then on (refused beyond its tare limit).  Then the *run*: the frames, tared, go to the controller
and its commands to the DAQ through the arming gate (:class:`hybrid_common.arming.ArmGate`, :attr:`DaqSession.gate`,
stepped once per run-phase frame with the DAQ's sample index): ``shadow`` until the bridge is activated (zero force),
``armed``, ``disarming`` (the disarm ramp); rows where the bridge's command watchdog holds zero force are *safe
hold*.  The gate is stepped only in the run phase, so a bridge activated during the checks is armed from the first
run-phase frame, and never when a check refuses the run.  The run ends after ``run_s`` seconds of run phase (0: no
limit) or when no frame came for ``end_gap_s`` (0: never), whichever comes first.  At ``run_s`` a run still armed
is disarmed with the gate's ramp first (``disarm_ramp_s``: its ``N`` frames more, in mode ``disarming``, the ``j``-th
answer the command times ``1 - j / N``; ``disarmed_at_sample`` the first of them), and ends at the frame whose
factor reaches zero; after a gap there is no frame left to ramp on.  Then one "no command" frame (zero force) goes
out: the DAQ applies it from its next sample (the gate's ``disarmed_at_sample`` unless the ramp came first).
Without ``pretest`` every frame is in the run phase from the first on, untared.

Every frame used is a row of the :class:`~.control_record.ControlRecord` (when there is one).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hybrid_common.arming import ARMED, ArmGate

from .control_record import ControlRecord
from .daq_channels import ChannelMap
from .daq_codec import SEQ_MOD
from .daq_receiver import ReceiverCounters
from .pretest import (
    MIN_CHECK_FRAMES,
    MODE_ARMED,
    MODE_CHECK,
    MODE_DISARMING,
    MODE_SAFE_HOLD,
    MODE_SHADOW,
    MODE_TARE,
    Check,
    PhaseFrames,
    TareLimits,
    alive_check,
    count_check,
    finite_check,
    frame_rate_check,
    gap_check,
    import_check_libraries,
    noise_check,
    noise_floor,
    refusal,
    round_trip_check,
    saturation_check,
    tare_check,
)

#: Wall s beyond ``2 check_s`` the check phase waits for its frames before it is judged on what came.
CHECK_GRACE_S = 1.0
#: :attr:`DaqSession.phase` of the run (the frames go to the controller; their rows' modes are the gate's).
PHASE_RUN = -1


class DaqSession:
    """The phases of one bridge run (module docstring).  Call :meth:`start` when the bridge is ready,
    :meth:`on_frame` per delivered sensor frame, :meth:`on_sent` per command sent and :meth:`poll` now and then."""

    def __init__(self, cmap: ChannelMap, dt: float, *, pretest: bool, check_s: float, tare_s: float, run_s: float,
                 end_gap_s: float, limits: TareLimits, record: ControlRecord | None, ramp_n: int = 0) -> None:
        """``ramp_n``: samples of the arming gate's disarm ramp (``hybrid_common.arming.ramp_samples``)."""
        self.cmap, self.dt, self.pretest, self.limits, self.record = cmap, float(dt), bool(pretest), limits, record
        self.check_n = max(MIN_CHECK_FRAMES, round(check_s / dt))
        self.tare_n = max(1, round(tare_s / dt))
        self.check_deadline_s = 2.0 * check_s + CHECK_GRACE_S
        self.run_n = round(run_s / dt) if run_s > 0 else 0
        self.end_gap_s = float(end_gap_s)
        self.names = list(cmap.value_names)
        self.tare = np.zeros(len(self.names))
        self.tare_offsets: dict[str, float] = {}
        self.noise: dict[str, float] = {}
        self.checks: list[Check] = []
        self.refused = ""
        self.end_reason = ""
        self.done = False
        self.gate = ArmGate(ramp_n)
        #: the gate's force factor of the newest run-phase frame (0 before the run phase and after its end)
        self.factor = 0.0
        self.phase = MODE_CHECK if self.pretest else PHASE_RUN
        if self.pretest:  # at configure, not on the reader thread at the end of the check phase
            import_check_libraries()
        self._ramp_end = ""  # the end reason of a run being ramped out (``run_s`` reached while armed)
        self._t_ready: float | None = None
        self._last_seq: int | None = None
        self._sample = 0
        self._phase_start: int | None = None
        self._frames = PhaseFrames()
        self._sent: dict[int, float] = {}  # check phase: sample -> when its answer left
        self._rx0: tuple[int, int] = (0, 0)
        self._rx_detail = ""
        self.last_frame_t: float | None = None
        self._newest_row = (-1, -1)  # (seq, record row) of the newest frame recorded

    # -- frames ------------------------------------------------------------------------------------
    def start(self, now: float, rx: ReceiverCounters) -> None:
        """The bridge is ready: the check phase may begin (once)."""
        if self._t_ready is None:
            self._t_ready = now
            self._rx0 = self._rx_faults(rx)

    @property
    def started(self) -> bool:
        return self._t_ready is not None or not self.pretest

    @staticmethod
    def _rx_faults(rx: ReceiverCounters) -> tuple[int, int]:
        return rx.wrong_count, rx.corrupt.get("value", 0) + rx.corrupt.get("timestamp", 0)

    def _unwrap(self, seq: int) -> int:
        if self._last_seq is None:
            self._sample = int(seq)
        else:
            d = (int(seq) - self._last_seq) % SEQ_MOD
            self._sample += d if d < SEQ_MOD // 2 else d - SEQ_MOD
        self._last_seq = int(seq)
        return self._sample

    def on_frame(self, seq: int, stamp: float, raw: np.ndarray, phys: np.ndarray, t_arrival: float,
                 safe_hold: bool, rx: ReceiverCounters, last_error: str = "") -> int | None:
        """Account one delivered frame; its mode (``None``: not used -- before the start or after the end)."""
        if not self.started:
            return None
        self.last_frame_t = t_arrival
        sample = self._unwrap(seq)
        if self.done:
            return None
        if self._phase_start is None:
            self._phase_start = sample
        mode = self.phase
        if mode == PHASE_RUN:
            self.factor = self.gate.step(sample)
            mode = (MODE_SAFE_HOLD if safe_hold else MODE_SHADOW if self.factor == 0.0
                    else MODE_ARMED if self.factor == 1.0 else MODE_DISARMING)
        values = phys - self.tare
        if self.record is not None:
            self._newest_row = (seq, self.record.append(sample, seq, stamp, t_arrival, raw, values, mode))
        if self.phase in (MODE_CHECK, MODE_TARE):
            self._frames.add(sample, t_arrival, raw, phys)
        if last_error:
            self._rx_detail = last_error
        if self.phase == MODE_CHECK and sample - self._phase_start + 1 >= self.check_n:
            self._end_check(rx)
        elif self.phase == MODE_TARE and sample - self._phase_start + 1 >= self.tare_n:
            self._end_tare()
        elif self.phase == PHASE_RUN and self._ramp_end:
            if not self.gate.passing:  # this frame's factor reached zero: the ramp is over
                self._finish(self._ramp_end)
        elif self.phase == PHASE_RUN and self.run_n and sample - self._phase_start + 1 >= self.run_n:
            if self.gate.mode == ARMED and self.gate.ramp_n > 0:  # ramp out on the frames to come
                self.gate.disarm()
                self._ramp_end = "duration"
            else:
                self._finish("duration")
        return mode

    def on_sent(self, ref_seq: int, force: np.ndarray, t_sent: float, command: np.ndarray) -> None:
        """A command (or the zero force of the check and tare phases) answering the frame ``ref_seq`` left:
        ``force`` sent, made of the controller's ``command`` (story forces before the gate's factor)."""
        if self.record is not None:  # the newest row (the usual answer) is the newest of its seq: find's answer
            newest_seq, row = self._newest_row
            self.record.answer(row if ref_seq == newest_seq else self.record.find(ref_seq), force, t_sent, command)
        if self.phase == MODE_CHECK and self._last_seq == ref_seq:
            self._sent[self._sample] = t_sent

    def poll(self, now: float, rx: ReceiverCounters, quiet_since: float | None = None) -> None:
        """Time-driven ends: a check phase short of frames, or no frame for ``end_gap_s`` since the newest one
        arrived, or since ``quiet_since`` when given (monotonic s; lock-step: the answer to the newest frame, after
        which the DAQ owes the next one)."""
        if self.done or not self.started:
            return
        since = self.last_frame_t if quiet_since is None or self.last_frame_t is None else quiet_since
        if (self.phase == MODE_CHECK and self._t_ready is not None
                and now - self._t_ready > self.check_deadline_s):
            self._end_check(rx)
        elif self.end_gap_s > 0 and since is not None and now - since > self.end_gap_s:
            if self.phase in (MODE_CHECK, MODE_TARE):
                self._refuse(f"the DAQ stopped sending during the {'check' if self.phase == MODE_CHECK else 'tare'}"
                             f" phase (no frame for {self.end_gap_s:g} s)")
            else:
                self._finish("daq_gap")

    # -- phase ends --------------------------------------------------------------------------------
    def _end_check(self, rx: ReceiverCounters) -> None:
        sample, t_arr, raw, phys = self._frames.arrays(self.cmap.n_sensor, len(self.names))
        wrong0, nonfinite0 = self._rx0
        wrong1, nonfinite1 = self._rx_faults(rx)
        t_sent = np.array([self._sent.get(int(s), math.nan) for s in sample])
        self.noise = noise_floor(phys, self.names)
        self.checks = [
            frame_rate_check(sample, t_arr, 1.0 / self.dt), gap_check(sample),
            count_check(wrong1 - wrong0, self._rx_detail or "none"), finite_check(nonfinite1 - nonfinite0),
            alive_check(phys, self.names, list(self.cmap.sensor_names)), saturation_check(self.cmap, raw),
            noise_check(self.noise, self.limits), round_trip_check(t_arr, t_sent, self.dt)]
        why = refusal(self.checks)
        if why:
            self._refuse(why)
            return
        self.phase, self._phase_start, self._frames = MODE_TARE, None, PhaseFrames()

    def _end_tare(self) -> None:
        _s, _t, _raw, phys = self._frames.arrays(self.cmap.n_sensor, len(self.names))
        offsets = phys.mean(axis=0)
        self.tare_offsets = {n: float(v) for n, v in zip(self.names, offsets)}
        check = tare_check(self.tare_offsets, self.limits)
        self.checks.append(check)
        if not check.ok:
            self._refuse(refusal([check]))
            return
        self.tare = offsets
        self.phase, self._phase_start, self._frames = PHASE_RUN, None, PhaseFrames()

    def disarm(self) -> None:
        """The zero force of the end went out: the DAQ applies it from its next sample on (the gate stops there)."""
        self.gate.stop(self._sample + 1)
        self.factor = 0.0

    def _refuse(self, why: str) -> None:
        self.refused = why
        self._finish("refused")

    def _finish(self, reason: str) -> None:
        self.done, self.end_reason = True, reason

    @property
    def pretest_phase(self) -> str:
        """``hybrid_common.contract.PRETEST_PHASES``: ``check``, ``tare``, ``passed`` (the run phase) or
        ``refused``."""
        if self.refused:
            return "refused"
        return "check" if self.phase == MODE_CHECK else "tare" if self.phase == MODE_TARE else "passed"

    def pretest_status(self) -> dict[str, Any]:
        """The JSON object of ``hybrid_common.contract.PRETEST_STATUS`` (``PRETEST_STATUS_KEYS``)."""
        return {"phase": self.pretest_phase, "checks": [c.to_dict() for c in self.checks], "tare": self.tare_offsets,
                "refused": self.refused}

    def summary(self) -> dict[str, Any]:
        """``checks``, ``tare``, ``noise_floor``, ``refused``, ``end_reason`` and ``arming`` (the gate's ``mode``,
        ``armed_at_sample``, ``disarmed_at_sample``: DAQ sample indices) -- keys of the bridge's summary file."""
        return {"pretest": self.pretest, "checks": [c.to_dict() for c in self.checks], "tare": self.tare_offsets,
                "noise_floor": self.noise, "refused": self.refused, "end_reason": self.end_reason,
                "arming": {"mode": self.gate.mode, "armed_at_sample": self.gate.events.armed_at_sample,
                           "disarmed_at_sample": self.gate.events.disarmed_at_sample}}
