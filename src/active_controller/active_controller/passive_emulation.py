"""Passive devices emulated by the actuators (ROS-free): ``passive: emulated`` (docs/running_a_test.md).

A lab tests a hybrid design before it buys the dampers: the building is bare and the actuators add the forces the
design's passive story devices would, from the measured signals.  Story ``i`` (between floor ``i`` and ``i-1``, the
ground for ``i = 1``) with added stiffness ``k_i`` and damping ``c_i`` gets the story force

    ``s_i = -k_i d_i - c_i v_i``,  ``d_i = q_i - q_{i-1}``, ``v_i = qdot_i - qdot_{i-1}``

(``+s_i`` acts on floor ``i``, ``-s_i`` on floor ``i-1``: the sign convention of ``actuators/command``), from the
measured floor displacements (needed where ``k_i`` is not zero) and velocities (where ``c_i`` is not zero)
relative to the ground, on the first actuator of that story, clipped
to its own limit ``passive_force_limit`` (N; infinite = none).  Added masses cannot be emulated (refused).
"""

from __future__ import annotations

import math

import numpy as np
from hybrid_common.model import BuildingModel


class PassiveEmulator:
    """The emulated passive story forces of ``p`` (model device order, model units) on ``model``'s actuators."""

    def __init__(self, model: BuildingModel, p: np.ndarray, limit: float = math.inf) -> None:
        if not limit > 0:
            raise ValueError(f"passive_force_limit = {limit!r}: expected > 0 (N)")
        n = model.n_floors
        self.k, self.c = np.zeros(n), np.zeros(n)
        for dev, value in zip(model.devices, np.asarray(p, dtype=float)):
            if value == 0.0:
                continue
            if dev.kind == "mass":
                raise ValueError(f"passive emulated: {dev.name} = {value:g}: an added mass cannot be emulated by an "
                                 "actuator (install it, or use a design without it)")
            (self.k if dev.kind == "stiffness" else self.c)[dev.location - 1] += value
        names = model.sensor_names
        index = {name: i for i, name in enumerate(names)}
        actuators = [a.story for a in model.actuators]
        self.n_actuators = len(actuators)
        self.limit = float(limit)
        self.stories = [i for i in range(n) if self.k[i] != 0.0 or self.c[i] != 0.0]
        #: per emulated story: (actuator index, pos i, pos i-1, vel i, vel i-1); -1 = the ground or a signal whose
        #: coefficient is zero (read as zero)
        self._rows: list[tuple[int, int, int, int, int]] = []
        for i in self.stories:
            story = i + 1
            if story not in actuators:
                raise ValueError(f"passive emulated: story_{story} has passive devices (stiffness {self.k[i]:g}, "
                                 f"damping {self.c[i]:g}) but no actuator; actuators on stories "
                                 f"{sorted(set(actuators))}")
            quantities = [q for q, coef in (("position", self.k[i]), ("velocity", self.c[i])) if coef != 0.0]
            needed = [f"floor_{f}.{q}" for q in quantities for f in (story, story - 1) if f > 0]
            missing = [s for s in needed if s not in index]
            if missing:
                raise ValueError(f"passive emulated: story_{story} needs the measured signals {missing}; the model "
                                 f"measures {names}")
            at = [index.get(f"floor_{f}.{q}", -1) for q in ("position", "velocity") for f in (story, story - 1)]
            self._rows.append((actuators.index(story), at[0], at[1], at[2], at[3]))
        self.samples_limited = 0
        self.peak = 0.0

    def rebuilt(self, model: BuildingModel, p: np.ndarray) -> PassiveEmulator:
        """An emulator of new passive parameters ``p`` (a design push) with this one's limit, keeping its counters
        (``samples_limited``, ``peak``: of the whole run); ``ValueError`` as the constructor."""
        new = PassiveEmulator(model, p, self.limit)
        new.samples_limited, new.peak = self.samples_limited, self.peak
        return new

    @property
    def active(self) -> bool:
        """Some story force is emulated (``p`` has a story device)."""
        return bool(self._rows)

    def story_forces(self, y: np.ndarray) -> np.ndarray:
        """The emulated story force per actuator (N, model actuator order) for the measured signals ``y`` (model
        sensor order), each clipped to ``limit``; counts the limited samples and the peak (before the limit)."""
        s = np.zeros(self.n_actuators)
        limited = False
        for (a, p1, p0, v1, v0), i in zip(self._rows, self.stories):
            d = y[p1] - (y[p0] if p0 >= 0 else 0.0)
            v = y[v1] - (y[v0] if v0 >= 0 else 0.0)
            f = -self.k[i] * d - self.c[i] * v
            self.peak = max(self.peak, abs(f))
            if abs(f) > self.limit:
                f = math.copysign(self.limit, f)
                limited = True
            s[a] += f
        self.samples_limited += limited
        return s

    def summary(self) -> dict[str, float | int | list[str] | None]:
        """``stories`` emulated, ``limit`` (N; None = none), ``samples_limited``, ``peak`` (N, before the limit)."""
        return {"stories": [f"story_{i + 1}" for i in self.stories],
                "limit": None if math.isinf(self.limit) else self.limit,
                "samples_limited": self.samples_limited, "peak": self.peak}
