"""Exact sampled simulation of an evaluation model: the building as it is, actuators, delay, table, sensors (ROS-free).

The plant a run meets (:mod:`hybrid_common.evaluation_model`) is one continuous LTI system, sampled exactly:

* the building (:func:`hybrid_common.evaluation_model.resolve_building`, the design's passive devices ``p``
  added) ``M qddot + D qdot + K q = T s - M 1 a_t`` with ``s`` the actuator story forces (N) and ``a_t`` the
  table acceleration (m/s^2), state ``[q; qdot]``;
* the actuators from command ``c`` to force ``s``: ideal ``s = c``, first order ``tau s' = c - s`` (state
  ``s``) or second order ``s'' + 2 zeta omega_n s' + omega_n^2 s = omega_n^2 c`` (states ``s, s'``);
* the table from the commanded ground acceleration ``a_g`` to ``a_t``: ideal, first order or second order
  (states ``a_t`` (, ``a_t'``)) with unit static gain.

The command ``c_k`` is held over one period and reaches the actuators after the transport delay ``(d + f) T``;
``a_g`` is linear between its samples.  :func:`hybrid_common.sampled_delay.sample_with_delay` integrates both
sub-intervals of the period exactly (matrix exponentials of the augmented system; no Euler step) and
:func:`~hybrid_common.sampled_delay.delay_augmented` keeps the ``d + 1`` past commands as states, so the full
discrete state is ``xi = [q; qdot; actuator states; table states; c_{k-1}; ..; c_{k-d-1}]`` (:attr:`x`).

The non-linear parts act at the sample instants only: the command's dead band, force limit, stroke limit and
rate limit (:meth:`EvaluationPlant.process_command`, in that order) and the sensor model of
:meth:`EvaluationPlant.measure` (bias, Gaussian noise, saturation and quantisation, dropout) from a seeded
generator.  The interface is that of :class:`structure_sim.simulation.StructureSimulator` (``step``,
``measure``, ``response``, ``set_p``, ``reset``, ``t``, ``k``, ``dt``, ``x``), so a plant loop can use either:
:func:`make_plant` gives the one a run meets (``PlantLoop`` of ``structure-sim``, ``fake-daq``) and
:func:`plant_description` what its record says of it.
Units: those of the model (SI: m, m/s, m/s^2, N, s).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hybrid_common.actuation import ActuatorMap
from hybrid_common.evaluation_model import EvaluationModel, resolve_building
from hybrid_common.model import BuildingModel, ModelError, check_p_in_box
from hybrid_common.plant import structural_matrices
from hybrid_common.sampled_delay import delay_augmented, sample_with_delay
from hybrid_common.sampled_loop import lowpass_filter

from .simulation import Response, StructureSimulator, continuous_matrices


class EvaluationPlant:
    """Sampled plant of ``evaluation`` for the design model ``model``.

    ``dt`` sample period (s); ``p`` the design's passive parameters (device order, model units); ``seed`` the
    sensor generator's seed; ``building_seed`` overrides ``building.random.seed``.  Starts at rest, ``t = 0``.
    """

    def __init__(self, model: BuildingModel, evaluation: EvaluationModel, dt: float, p: np.ndarray | None = None,
                 seed: int = 0, building_seed: int | None = None) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: sample period must be a finite number > 0 (s), got {dt!r}")
        self.model = model
        self.evaluation = evaluation
        self.dt = float(dt)
        self.N = model.n_floors
        self.building, self.building_report = resolve_building(evaluation, model, building_seed)
        amap = ActuatorMap(model)
        self.T = amap.T
        if np.linalg.matrix_rank(self.T) < self.T.shape[1]:
            raise ModelError(f"actuators: {amap.names} do not give independent story forces; the evaluation plant "
                             "needs one command per actuator")
        self.n_act = self.T.shape[1]
        self._T_pinv = np.linalg.pinv(self.T)
        self._elongation = np.asarray(amap.cos)[:, None] * self.T.T  # (n_act, N): drift cos(angle)
        self.actuator_spec = evaluation.actuators
        self.table_spec = evaluation.table
        self.C = np.zeros((len(model.sensors), 2 * self.N))
        for r, s in enumerate(model.sensors):
            self.C[r, (s.floor - 1) + (self.N if s.quantity == "velocity" else 0)] = 1.0
        specs = [evaluation.sensor(s.quantity) for s in model.sensors]
        self._bias = np.array([s.bias for s in specs])
        self._noise = np.array([s.noise for s in specs])
        self._range = np.array([s.range if s.range else np.inf for s in specs])
        self._step = np.array([s.step for s in specs])
        self._code_lo = np.array([-(2.0 ** (s.bits - 1)) if s.bits else -np.inf for s in specs])
        self._code_hi = np.array([2.0 ** (s.bits - 1) - 1 if s.bits else np.inf for s in specs])
        self._dropout = np.array([s.dropout for s in specs])
        self._drop_nan = np.array([s.dropout_value == "nan" for s in specs])
        self._quantised = self._step > 0
        self._any_quantised = bool(self._quantised.any())
        self._all_quantised = bool(self._quantised.all())
        self._rng = np.random.default_rng([int(seed), 16])
        self._last_reported: np.ndarray | None = None
        self.k = 0
        self.set_p(np.zeros(len(model.devices)) if p is None else p)
        self.x = np.zeros(self.n_states)

    # -- the linear part -------------------------------------------------------------------------
    def set_p(self, p: np.ndarray) -> None:
        """Change the passive devices (keeps the state): rebuilds the continuous system and its exact sampling."""
        p = np.asarray(p, dtype=float)
        check_p_in_box(self.model, p)
        self.p = p.copy()
        self.M, self.D, self.K = structural_matrices(self.building, self.p)
        self._Minv = np.linalg.inv(self.M)
        Ab, Bf, Bg = continuous_matrices(self.building, self.p)
        a, t = self.actuator_spec, self.table_spec
        Aa, Ba, Ca = lowpass_filter(a.order, a.tau, a.omega_n, a.zeta, self.n_act)
        At, Bt, Ct = lowpass_filter(t.order, t.tau, t.omega_n, t.zeta, 1)
        nb, na, nt = Ab.shape[0], Aa.shape[0], At.shape[0]
        n = nb + na + nt
        A = np.zeros((n, n))
        Bu = np.zeros((n, self.n_act))
        Bw = np.zeros((n, 1))
        A[:nb, :nb] = Ab
        BfT = Bf @ self.T
        if na:
            A[nb:nb + na, nb:nb + na] = Aa
            A[:nb, nb:nb + na] = BfT @ Ca
            Bu[nb:nb + na] = Ba
        else:
            Bu[:nb] = BfT
        if nt:
            A[nb + na:, nb + na:] = At
            A[:nb, nb + na:] = Bg @ Ct
            Bw[nb + na:] = Bt
        else:
            Bw[:nb] = Bg
        self.A_continuous, self.Bu_continuous, self.Bw_continuous = A, Bu, Bw
        self.n_continuous, self._nb, self._na, self._nt = n, nb, na, nt
        self._Ca = Ca
        self.delayed = sample_with_delay(A, Bu, self.dt, self.evaluation.delay, Bw)
        self.sampled = delay_augmented(self.delayed)
        self._gw0 = self.sampled.Gw0[:, 0]
        self._gw1 = self.sampled.Gw1[:, 0]
        self._prev = self.sampled.n_plant  # u_{k-1}: the first stored command
        self._force_limited = bool(np.isfinite(a.force_limit))
        self._stroke_limited = bool(np.isfinite(a.stroke_limit))
        self._rate_limited = bool(np.isfinite(a.rate_limit))
        self._rate_room = a.rate_limit * self.dt if self._rate_limited else np.inf

    @property
    def n_states(self) -> int:
        """Size of the full discrete state :attr:`x` (continuous states and stored commands)."""
        return int(self.sampled.F.shape[0])

    # -- time stepping ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Current sample time ``k dt`` (s)."""
        return self.k * self.dt

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Back to ``t = 0`` with state ``x0``: a full state, a building state ``[q; qdot]`` (the rest at rest),
        or ``None`` (rest).  The sensor hold memory is cleared."""
        x = np.zeros(self.n_states)
        if x0 is not None:
            x0 = np.asarray(x0, dtype=float).reshape(-1)
            if x0.size not in (self.n_states, 2 * self.N):
                raise ValueError(f"x0: expected {2 * self.N} (building) or {self.n_states} (full) values, "
                                 f"got {x0.size}")
            x[:x0.size] = x0
        self.x = x
        self.k = 0
        self._last_reported = None

    def story_commands(self, floor_forces: np.ndarray | list[float] | None) -> np.ndarray:
        """Actuator story-force commands (N) ``c`` with ``T c = f`` for floor forces ``f`` (all N floors)."""
        if floor_forces is None:
            return np.zeros(self.n_act)
        f = np.asarray(floor_forces, dtype=float).reshape(-1)
        if f.shape != (self.N,):
            raise ValueError(f"floor_forces: expected {self.N} values (floors 1..{self.N}), got {f.shape[0]}")
        if not np.all(np.isfinite(f)):
            raise ValueError("floor_forces: contains NaN or inf")
        return self._T_pinv @ f

    def process_command(self, command: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """The command as the actuators take it at this sample (N): dead band, force limit, stroke limit (from the
        state's story drifts), rate limit (against the previous command stored in the state).  No side effects."""
        a = self.actuator_spec
        x = self.x if x is None else x
        c = np.asarray(command, dtype=float).reshape(-1)
        if a.dead_band > 0:
            c = np.where(np.abs(c) <= a.dead_band, 0.0, c - a.dead_band * np.sign(c))
        if self._force_limited:
            c = np.minimum(np.maximum(c, -a.force_limit), a.force_limit)
        if self._stroke_limited:
            e = self._elongation @ x[:self.N]
            c = np.where((np.abs(e) >= a.stroke_limit) & (c * e > 0), 0.0, c)
        if self._rate_limited:
            prev = x[self._prev:self._prev + self.n_act]
            c = np.minimum(np.maximum(c, prev - self._rate_room), prev + self._rate_room)
        return c

    def step(self, floor_forces: np.ndarray | list[float] | None, ground_accel: float,
             ground_accel_next: float | None = None) -> np.ndarray:
        """One exact period ``[t_k, t_{k+1})`` for commanded floor forces ``f`` (N, all floors; ``T c = f``) and
        commanded ground acceleration ``a_g(t_k)`` (held, or ramped to ``ground_accel_next``).  Returns the new
        full state."""
        return self.step_story(self.story_commands(floor_forces), ground_accel, ground_accel_next)

    def step_story(self, command: np.ndarray, ground_accel: float, ground_accel_next: float | None = None
                   ) -> np.ndarray:
        """:meth:`step` with the actuator story-force commands ``c`` (N, actuator order) given directly."""
        ag = float(ground_accel)
        dag = 0.0 if ground_accel_next is None else float(ground_accel_next) - ag
        if not (np.isfinite(ag) and np.isfinite(dag)):
            raise ValueError("ground_accel: must be finite")
        c = self.process_command(command)
        s = self.sampled
        self.x = s.F @ self.x + s.Gu @ c + self._gw0 * ag + self._gw1 * dag
        self.k += 1
        return self.x.copy()

    # -- outputs ---------------------------------------------------------------------------------
    def actuator_forces(self, floor_forces: np.ndarray | list[float] | None = None, x: np.ndarray | None = None
                        ) -> np.ndarray:
        """Story forces (N) the actuators apply just after the current sample (or at state ``x``); ``floor_forces``
        is the command about to be issued, used only when it acts at once (ideal actuators, no delay)."""
        x = self.x if x is None else x
        nb = self._nb
        if self._na:
            return self._Ca @ x[nb:nb + self._na]
        d, frac = self.delayed.d, self.delayed.frac
        if frac > 0:
            return self.sampled.past_command(x, d + 1).copy()
        if d > 0:
            return self.sampled.past_command(x, d).copy()
        return self.process_command(self.story_commands(floor_forces), x)

    def table_accel(self, ground_accel: float, x: np.ndarray | None = None) -> float:
        """Table acceleration at the current sample (m/s^2); ``ground_accel`` is the commanded ``a_g(t_k)``."""
        if not self._nt:
            return float(ground_accel)
        x = self.x if x is None else x
        return float(x[self._nb + self._na])

    def measure(self, noisy: bool = True) -> np.ndarray:
        """Measured signals at the current sample in ``model.sensors`` order (m, m/s).

        ``noisy=False``: the true values.  Else per channel: ``+ bias + noise N(0, 1)``, saturation at ``+-range``
        and quantisation to ``bits``, then with probability ``dropout`` the value is lost (the last reported value
        is repeated, or NaN).  Every call draws the same number of random values.
        """
        y = self.C @ self.x[:2 * self.N]
        if not noisy:
            return y
        gauss = self._rng.standard_normal(y.shape)
        lost = self._rng.random(y.shape) < self._dropout
        y = y + self._bias + self._noise * gauss
        y = np.minimum(np.maximum(y, -self._range), self._range)
        if self._all_quantised:
            y = np.minimum(np.maximum(np.round(y / self._step), self._code_lo), self._code_hi) * self._step
        elif self._any_quantised:
            q = self._quantised
            codes = np.minimum(np.maximum(np.round(y[q] / self._step[q]), self._code_lo[q]), self._code_hi[q])
            y[q] = codes * self._step[q]
        if lost.any():
            held = y if self._last_reported is None else self._last_reported
            y = np.where(lost, np.where(self._drop_nan, np.nan, held), y)
        self._last_reported = y  # a NaN channel never holds, so its NaN is never reused
        return y

    def response(self, floor_forces: np.ndarray | list[float] | None = None, x: np.ndarray | None = None
                 ) -> Response:
        """True response at the current sample (or at full state ``x``): ``abs_acc = qddot + a_t =
        M^-1 (T s - D qdot - K q)`` with ``s`` the actuator forces just after the sample
        (:meth:`actuator_forces`; ``floor_forces`` is the command about to be issued)."""
        x = self.x if x is None else np.asarray(x, dtype=float)
        q, qd = x[:self.N], x[self.N:2 * self.N]
        f = self.T @ self.actuator_forces(floor_forces, x)
        acc = self._Minv @ (f - self.D @ qd - self.K @ q)
        return Response(q.copy(), qd.copy(), acc)

    def describe(self) -> dict[str, Any]:
        """What ran: the evaluation model, the resolved building, the actuator and table orders, the delay split."""
        return {
            "evaluation_model": self.evaluation.name,
            "building": self.building_report,
            "actuator_order": self.actuator_spec.order,
            "table_order": self.table_spec.order,
            "delay_s": self.evaluation.delay,
            "delay_samples": [self.delayed.d, self.delayed.frac],
            "sample_period_s": self.dt,
        }


#: Either plant: the design model (:class:`StructureSimulator`) or an evaluation model (:class:`EvaluationPlant`).
Plant = StructureSimulator | EvaluationPlant


def make_plant(model: BuildingModel, dt: float, p: np.ndarray | None = None,
               evaluation: EvaluationModel | None = None, noise_std: float | None = None, seed: int = 0,
               building_seed: int | None = None) -> Plant:
    """The plant a run meets: the design model with Gaussian sensor noise ``noise_std`` (default the model's
    ``sensor_noise``) or, with ``evaluation``, its exact sampled plant (whose ``sensors`` section gives the sensor
    model: ``noise_std`` must then be ``None``).  ``seed`` seeds the sensor generator, ``building_seed`` overrides
    ``building.random.seed``."""
    if evaluation is None:
        return StructureSimulator(model, dt, p, noise_std=noise_std, seed=seed)
    if noise_std is not None:
        raise ValueError("noise_std: with an evaluation model the sensor noise is its sensors section's")
    return EvaluationPlant(model, evaluation, dt, p, seed=seed, building_seed=building_seed)


def plant_description(plant: Plant) -> dict[str, Any] | None:
    """What the plant record says of the evaluation model that ran (``None``: the design model)."""
    return plant.describe() if isinstance(plant, EvaluationPlant) else None
