"""Sample-by-sample plant loop (ROS-free): command validation, zero-order hold and the record timeline.

Timeline (``docs/topic_contract.md``, Timing): samples ``k = 0 .. K`` at ``t_k = k dt``, ``K + 1`` = number of
resampled ground-acceleration values.  :meth:`PlantLoop.sample` gives the measurement of sample ``k``; commands
received afterwards set the held actuator story forces; :meth:`PlantLoop.advance` returns the true response of
sample ``k`` (absolute acceleration with the force applied over ``[t_k, t_{k+1})``), integrates that interval
exactly (force ZOH, ground FOH) and moves to ``k + 1``.  After sample ``K`` the run is :attr:`PlantLoop.done`.

Each held command carries the index of the sensor sample it answers (``command_index``, -1: none).  The
:class:`~structure_sim.watchdog.CommandWatchdog` scales the held force to zero over a sample whose command is too
old, and every advanced sample is a row of the :class:`~structure_sim.plant_record.PlantRecord` (the force
actually applied and the command it came from).  The plant is the design model or, with ``evaluation``, the exact
sampled evaluation plant (:func:`structure_sim.evaluation_plant.make_plant`); the record then says which
evaluation model ran.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from hybrid_common.actuation import ActuationError, ActuatorMap
from hybrid_common.evaluation_model import EvaluationModel
from hybrid_common.model import BuildingModel

from .evaluation_plant import make_plant, plant_description
from .plant_record import PlantRecord
from .simulation import Response
from .watchdog import CommandWatchdog

_MISSING = object()  # an attribute the plant did not have before set_p (PlantLoop.prepare_p)


@dataclass
class LoopCounters:
    """Counts of received commands: ``accepted``, ``malformed`` (ignored, force set to zero), ``clipped``
    (accepted, but some story force beyond the physical limit was clipped) and ``stale`` (valid, but answering
    no sample of the watchdog's window: not applied, the held force is unchanged)."""

    accepted: int = 0
    malformed: int = 0
    clipped: int = 0
    stale: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"accepted": self.accepted, "malformed": self.malformed, "clipped": self.clipped,
                "stale": self.stale}


class PlantLoop:
    """The simulated plant's timeline.  ``ground_accel``: ``a_g`` at ``t_k = k dt`` (m/s^2 or model units);
    ``evaluation``: the evaluation model the plant is (``None``: the design model; ``building_seed`` overrides its
    ``building.random.seed``)."""

    def __init__(self, model: BuildingModel, dt: float, ground_accel: np.ndarray, p: np.ndarray | None = None,
                 noise_std: float | None = None, seed: int = 0, command_timeout: float = 0.0,
                 ramp_time: float = 0.0, record: bool = True, evaluation: EvaluationModel | None = None,
                 building_seed: int | None = None) -> None:
        self.model = model
        self.sim = make_plant(model, dt, p, evaluation, noise_std, seed, building_seed)
        self.ag = np.asarray(ground_accel, dtype=float).reshape(-1)
        if self.ag.size < 1 or not np.all(np.isfinite(self.ag)):
            raise ValueError("ground_accel: needs at least one finite sample")
        try:
            self.actuators: ActuatorMap | None = ActuatorMap(model)
        except ActuationError:
            self.actuators = None  # no usable actuators: every command is rejected
        self.actuator_names: list[str] = [a.name for a in model.actuators]
        self._index = {n: i for i, n in enumerate(self.actuator_names)}
        self.story_forces = np.zeros(len(self.actuator_names))  # held command s (N)
        self.command_index = -1  # the sensor sample the held command answers (-1: none)
        self.received_k: int | None = None  # the sample during which the last accepted command arrived
        self.counters = LoopCounters()
        self.watchdog = CommandWatchdog(dt, command_timeout, ramp_time)
        self.record = PlantRecord(self.ag.size if record else 0, model.n_floors, len(self.actuator_names),
                                  plant_description(self.sim))
        self.applied = np.zeros(len(self.actuator_names))  # story forces applied over the last advanced sample
        #: the arming factor of the next advanced sample (``hybrid_common.arming.ArmGate``; 1 = armed)
        self.arm_factor = 1.0
        self.done = False

    @property
    def k(self) -> int:
        return self.sim.k

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def n_samples(self) -> int:
        return int(self.ag.size)

    @property
    def t(self) -> float:
        """Time of the current sample (s)."""
        return self.sim.t

    def prepare_p(self, p: np.ndarray) -> dict[str, Any]:
        """What ``set_p(p)`` of the plant would change (its matrices and their sampling; milliseconds of CPU),
        computed on a shallow copy, so the running plant is untouched: :meth:`install_p` swaps it in between two
        samples.  Both plants' ``set_p`` rebind their attributes and never change an array in place (the state
        ``x``, ``k`` is not touched).  Raises as ``set_p`` does (``ModelError``: outside the box)."""
        trial = copy.copy(self.sim)
        before = dict(vars(trial))
        trial.set_p(p)
        return {name: value for name, value in vars(trial).items() if before.get(name, _MISSING) is not value}

    def install_p(self, prepared: dict[str, Any]) -> None:
        """Swap in what :meth:`prepare_p` computed (reference assignments only; the state is kept)."""
        vars(self.sim).update(prepared)

    @property
    def floor_forces(self) -> np.ndarray:
        """Forces (N) on all floors from the held story forces, ``f = T s``."""
        if self.actuators is None:
            return np.zeros(self.model.n_floors)
        return self.actuators.floor_forces(self.story_forces)

    def sample(self) -> tuple[float, np.ndarray, float]:
        """``(t_k, y_k, a_g(t_k))``: sample time (s), measured signals (model.sensors order), ground acceleration."""
        return self.sim.t, self.sim.measure(), float(self.ag[self.sim.k])

    def set_command(self, names: Sequence[str], efforts: Sequence[float] | np.ndarray,
                    command_index: int | None = -1) -> str | None:
        """Validate and hold actuator story forces ``efforts`` (N) named ``names``, answering sensor sample
        ``command_index`` (-1: not tracked, offline use without the watchdog; ``None``: no known sample).

        Returns ``None`` when accepted, else the reason.  A malformed command is counted and the held force is set
        to **zero** (never keep pushing on a bad command).  A valid command is *stale* when ``command_index`` is
        ``None`` (answers no known sample) or older than the watchdog allows: counted, not applied, the held
        force unchanged (the watchdog zeroes it when no accepted one follows).
        """
        reason = self._validate(names, efforts)
        if reason is not None:
            self.counters.malformed += 1
            self.story_forces = np.zeros(len(self.actuator_names))
            self.command_index = -1
            return reason
        if command_index is None or (command_index >= 0 and not self.watchdog.accepts(self.k - command_index)):
            self.counters.stale += 1
            if command_index is None:
                return "stale: answers no recent sensor sample"
            return (f"stale: answers sample {command_index}, more than {self.watchdog.window_samples} samples "
                    f"before sample {self.k}")
        if names is self.actuator_names or list(names) == self.actuator_names:  # model order (the usual case)
            s = np.array(efforts, dtype=float)
        else:
            s = np.zeros(len(self.actuator_names))
            for n, e in zip(names, efforts):
                s[self._index[n]] = float(e)
        assert self.actuators is not None  # _validate refuses every command when the model has no actuators
        s, clipped = self.actuators.clip_physical(s)
        if np.logical_or.reduce(clipped):  # .any(), without its Python wrapper (once per command)
            self.counters.clipped += 1
        self.counters.accepted += 1
        self.story_forces = s
        self.command_index = int(command_index)
        if command_index >= 0:
            self.received_k = self.k
        return None

    def validate(self, names: Sequence[str], efforts: Sequence[float] | np.ndarray) -> str | None:
        """Why a command is malformed (``None``: well formed); no side effects."""
        return self._validate(names, efforts)

    def _validate(self, names: Sequence[str], efforts: Sequence[float] | np.ndarray) -> str | None:
        if self.actuators is None:
            return f"the model has no usable actuators ({self.actuator_names})"
        names = list(names)
        if names == self.actuator_names and len(efforts) == len(names):  # model order: only the values to check
            finite = np.logical_and.reduce(np.isfinite(np.asarray(efforts, dtype=float)))  # .all(), no wrapper
            return None if finite else "effort contains NaN or inf"
        if len(names) != len(self.actuator_names):
            return f"expected {len(self.actuator_names)} actuator names {self.actuator_names}, got {len(names)}"
        if len(efforts) != len(names):
            return f"effort has {len(efforts)} values for {len(names)} names"
        unknown = [n for n in names if n not in self._index]
        if unknown:
            return f"unknown actuator name(s) {unknown}; expected {self.actuator_names}"
        if len(set(names)) != len(names):
            return f"duplicate actuator names in {names}"
        if not np.all(np.isfinite(np.asarray(efforts, dtype=float))):
            return "effort contains NaN or inf"
        return None

    def advance(self) -> tuple[float, Response]:
        """Response of the current sample with the held force, then integrate to the next sample.

        Returns ``(t_k, response_k)``; after the last sample sets :attr:`done` (no integration past the record).
        """
        if self.done:
            raise RuntimeError("the run is finished")
        k, t = self.sim.k, self.sim.t
        ci = self.command_index
        factor = self.watchdog.factor(None if self.received_k is None else k - self.received_k) * self.arm_factor
        if factor == 1.0:
            self.applied[:] = self.story_forces
        else:
            np.multiply(self.story_forces, factor, out=self.applied)
            if factor == 0.0:
                ci = -1
        f = self.actuators.floor_forces(self.applied) if self.actuators is not None else np.zeros(self.model.n_floors)
        resp = self.sim.response(f)
        self.record.add(k, t, resp.q, resp.qdot, resp.abs_acc, float(self.ag[k]), self.applied, ci)
        if k + 1 < self.n_samples:
            self.sim.step(f, self.ag[k], self.ag[k + 1])
        else:
            self.done = True
        return t, resp
