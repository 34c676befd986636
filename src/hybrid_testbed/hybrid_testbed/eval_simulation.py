"""The sampled closed loop of one design under one ground motion (ROS-free), run as the ROS nodes run it
(linear fast path or stepwise node pipeline; see :mod:`hybrid_testbed.evaluation`), on the design model
(:func:`simulate_closed_loop`) or on an evaluation model's exact sampled plant
(:func:`simulate_on_evaluation_plant`)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from active_controller.discrete_controller import DiscreteController
from hybrid_common.actuation import ActuationError, ActuatorMap
from hybrid_common.discretisation import discretise, sampled_closed_loop
from hybrid_common.evaluation_model import EvaluationModel
from hybrid_common.model import BuildingModel
from hybrid_common.plant import Controller, build_plant, standard_plant
from hybrid_common.sampled_loop import loop_radius
from structure_sim.evaluation_plant import EvaluationPlant
from structure_sim.ground_motion import load_record
from structure_sim.simulation import StructureSimulator

from .eval_config import EvaluationError


@lru_cache(maxsize=32)
def _record(name: str, component: str):  # noqa: ANN202
    return load_record(name, component)


def ground_acceleration(record: str, scale: float, dt: float, time_scale: float, duration: float = 0.0,
                        tail: float = 0.0, component: str = "hor1") -> np.ndarray:
    """Record ``record`` with time axis x ``time_scale`` and amplitude x ``scale``, resampled at ``t_k = k dt`` by
    linear interpolation (``GroundMotion.resample``), ``duration`` s (0 = whole record) plus ``tail`` s of zeros."""
    gm = _record(record, component).scaled(None, time_scale)
    d = duration if duration > 0 else gm.duration
    ag = gm.resample(dt, d + tail) * float(scale)
    return ag


@dataclass
class SimResult:
    """Sampled histories, sample ``k`` at ``t_k = k dt``: ``q``, ``qdot`` (K, N) relative to the ground,
    ``abs_acc`` (K, N), ``u`` (K, n_u) requested design floor forces, ``s`` (K, n_act) achieved actuator story
    forces, ``f`` (K, N) applied floor forces, ``ag`` (K,) ground acceleration.  ``path`` is ``linear`` or
    ``stepwise``; ``saturated`` the fraction of samples where some device limit was active; ``stable`` False
    when the sampled loop is unstable (histories then empty).  On an evaluation plant ``building`` is the building
    the run met and ``plant`` what the plant record says of it (:meth:`EvaluationPlant.describe`); ``s`` then holds
    the forces the actuators really applied (after their dead band, limits, dynamics and delay)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    abs_acc: np.ndarray
    u: np.ndarray
    s: np.ndarray
    f: np.ndarray
    ag: np.ndarray
    path: str
    saturated: float
    stable: bool = True
    spectral_radius: float = 0.0
    building: BuildingModel | None = None
    plant: dict[str, Any] | None = None


def _linear_range(amap: Any) -> np.ndarray:
    """Largest ``|s|`` per actuator for which saturation is inactive (brace limit; tendons 2 cos min(T0, lim-T0))."""
    tendon = 2.0 * amap.cos * np.minimum(amap.pretension, amap.limits - amap.pretension)
    return np.where(amap.is_tendon, tendon, amap.limits)


def simulate_closed_loop(model: BuildingModel, p: np.ndarray, K: Controller, ag: np.ndarray, dt: float,
                         method: str = "zoh", saturation: bool = True, force_stepwise: bool = False,
                         noise_seed: int = 0) -> SimResult:
    """Simulate the sampled closed loop under ground accelerations ``ag`` (``t_k = k dt``).  See module doc."""
    p = np.asarray(p, dtype=float)
    ag = np.asarray(ag, dtype=float).reshape(-1)
    n = ag.size
    N = model.n_floors
    sim = StructureSimulator(model, dt, p, seed=noise_seed)
    Kd = discretise(K, dt, method)
    nu = Kd.n_outputs
    try:
        amap = ActuatorMap(model)
    except ActuationError:
        amap = None
    passive = Kd.n_states == 0 and not np.any(Kd.Dd)
    if amap is None and not passive:
        raise EvaluationError("actuators: the model's actuators cannot realise the design's floor forces")
    # linear maps u -> s (requested story forces) and s -> f (floor forces on all floors)
    if amap is not None:
        n_act = len(amap.names)
        S = np.column_stack([amap.story_forces(e) for e in np.eye(nu)]) if nu else np.zeros((n_act, 0))
        Tm = amap.T
        lin = _linear_range(amap) if saturation else np.full(n_act, np.inf)
    else:
        n_act, S, Tm, lin = 0, np.zeros((0, nu)), np.zeros((N, 0)), np.zeros(0)
    Cy = sim.C
    # stability of the sampled loop (ZOH plant at dt with the discrete controller)
    rho = 0.0
    if not passive:
        rho = float(np.max(np.abs(np.linalg.eigvals(sampled_closed_loop(standard_plant(build_plant(model), p), Kd)))))
        if not rho < 1.0:
            e = np.zeros((0, N))
            return SimResult(np.zeros(0), e, e, e, np.zeros((0, nu)), np.zeros((0, n_act)), e, np.zeros(0),
                             "unstable", 0.0, False, rho)
    t = np.arange(n) * dt
    noisy = sim.noise_std > 0
    result = None
    if not noisy and not force_stepwise:
        result = _linear_run(sim, Kd, S, Tm, Cy, ag, t)
        if np.any(np.abs(result.s) > lin):
            result = None  # some device leaves its linear range: step the real pipeline
    if result is None:
        ctrl = DiscreteController(Kd, anti_windup=saturation)
        result = _stepwise_run(sim, ctrl, amap, S, Tm, ag, t, saturation, N, nu, n_act)
    result.spectral_radius = rho
    return result


def _linear_run(sim: Any, Kd: Any, S: np.ndarray, Tm: np.ndarray, Cy: np.ndarray, ag: np.ndarray,
                t: np.ndarray) -> SimResult:
    """Closed-loop recursion ``z_{k+1} = Acl z_k + b0 a_k + b1 (a_{k+1} - a_k)``, ``z = [x; xc]``."""
    n = ag.size
    nx, nc = sim.Phi.shape[0], Kd.n_states
    F = Tm @ S  # u -> f
    # u_k = Cd xc + Dd Cy x
    Ux = Kd.Dd @ Cy
    Uc = Kd.Cd
    Acl = np.zeros((nx + nc, nx + nc))
    Acl[:nx, :nx] = sim.Phi + sim.Gf @ F @ Ux
    Acl[:nx, nx:] = sim.Gf @ F @ Uc
    Acl[nx:, :nx] = Kd.Bd @ Cy
    Acl[nx:, nx:] = Kd.Ad
    b0 = np.concatenate([sim.Gg0 - sim.Gg1, np.zeros(nc)])
    b1 = np.concatenate([sim.Gg1, np.zeros(nc)])
    a_next = np.append(ag[1:], ag[-1] if n else 0.0)
    W = np.outer(ag, b0) + np.outer(a_next, b1)
    Z = np.empty((n, nx + nc))
    z = np.zeros(nx + nc)
    for k in range(n):
        Z[k] = z
        z = Acl @ z + W[k]
    X, XC = Z[:, :nx], Z[:, nx:]
    U = X @ Ux.T + XC @ Uc.T
    Sf = U @ S.T
    Ff = Sf @ Tm.T
    return _finish(sim, X, U, Sf, Ff, ag, t, "linear", 0.0)


def _stepwise_run(sim: Any, ctrl: Any, amap: Any, S: np.ndarray, Tm: np.ndarray, ag: np.ndarray, t: np.ndarray,
                  saturation: bool, N: int, nu: int, n_act: int) -> SimResult:
    """Sample by sample through the simulator, controller and actuator map (the node pipeline)."""
    n = ag.size
    sim.reset()
    X = np.empty((n, 2 * N))
    U = np.empty((n, nu))
    Sa = np.empty((n, n_act))
    Ff = np.empty((n, N))
    sat = 0
    for k in range(n):
        X[k] = sim.x
        y = sim.measure()
        u, s, f, saturated = _control(ctrl, amap, y, saturation, N)
        sat += saturated
        U[k], Sa[k], Ff[k] = u, s, f
        if k + 1 < n:
            sim.step(f, ag[k], ag[k + 1])
    return _finish(sim, X, U, Sa, Ff, ag, t, "stepwise", sat / max(n, 1))


def _control(ctrl: Any, amap: Any, y: np.ndarray, saturation: bool, N: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """One sample of the node pipeline: ``(u, s, f, saturated)`` for measurement ``y`` (controller output, story
    forces, floor forces, whether a device limit was active), the controller state advanced."""
    u = ctrl.output(y)
    saturated = False
    if amap is not None:
        if saturation:  # as the node: the applied floor forces fed back into the state (anti-windup)
            cmd = amap.command(u)
            s, _ = amap.clip_physical(cmd.achieved)
            saturated = bool(cmd.saturated.any())
            ctrl.advance(y, u, amap.Tc @ cmd.achieved)
        else:
            s = amap.story_forces(u)
            ctrl.advance(y)
        f = amap.floor_forces(s)
    else:
        s, f = np.zeros(0), np.zeros(N)
        ctrl.advance(y)
    return u, s, f, saturated


def _finish(sim: Any, X: np.ndarray, U: np.ndarray, Sa: np.ndarray, Ff: np.ndarray, ag: np.ndarray, t: np.ndarray,
            path: str, sat: float) -> SimResult:
    N = sim.N
    q, qd = X[:, :N], X[:, N:]
    # abs_acc = M^-1 (f - D qdot - K q), as StructureSimulator.response
    acc = (Ff - qd @ sim.D.T - q @ sim.K.T) @ np.linalg.inv(sim.M).T
    return SimResult(t, q, qd, acc, U, Sa, Ff, ag, path, sat)


def simulate_on_evaluation_plant(model: BuildingModel, evaluation: EvaluationModel, p: np.ndarray, K: Controller,
                                 ag: np.ndarray, dt: float, method: str = "zoh", saturation: bool = True,
                                 seed: int = 0, building_seed: int | None = None) -> SimResult:
    """The design ``(p, K)`` of ``model`` in closed loop with the exact sampled plant of ``evaluation``
    (:class:`structure_sim.evaluation_plant.EvaluationPlant`; sensor generator ``seed``, ``building_seed``
    overriding ``building.random.seed``) under ``ag`` at ``t_k = k dt``: stepwise through the node pipeline (the
    controller, the actuator map with its saturation feedback), the plant's sensors, actuators, delay and table in
    between.  A sample with a lost (NaN) channel is handled as the node handles a malformed one: zero force, not
    entered into the controller state.  Unstable (histories empty) when the linear sampled loop of the building the
    run meets with the evaluation model's actuators and delay is (:func:`hybrid_common.sampled_loop.loop_radius`).
    """
    p = np.asarray(p, dtype=float)
    ag = np.asarray(ag, dtype=float).reshape(-1)
    n, N = ag.size, model.n_floors
    plant = EvaluationPlant(model, evaluation, dt, p, seed=seed, building_seed=building_seed)
    Kd = discretise(K, dt, method)
    nu = Kd.n_outputs
    amap = ActuatorMap(model)
    n_act = len(amap.names)
    passive = Kd.n_states == 0 and not np.any(Kd.Dd)
    rho = 0.0
    if not passive:
        rho = loop_radius(standard_plant(build_plant(plant.building), p), Kd, evaluation.delay, evaluation.actuators)
        if not rho < 1.0:
            e = np.zeros((0, N))
            return SimResult(np.zeros(0), e, e, e, np.zeros((0, nu)), np.zeros((0, n_act)), e, np.zeros(0),
                             "unstable", 0.0, False, rho, plant.building, plant.describe())
    ctrl = DiscreteController(Kd, anti_windup=saturation)
    Q, QD, ACC = np.empty((n, N)), np.empty((n, N)), np.empty((n, N))
    U, Sa, Ff = np.zeros((n, nu)), np.zeros((n, n_act)), np.zeros((n, N))
    zero_u, zero_f = np.zeros(nu), np.zeros(N)
    sat = 0
    for k in range(n):
        y = plant.measure()
        if passive or not np.isfinite(y).all():
            u, f = zero_u, zero_f
        else:
            u, _, f, saturated = _control(ctrl, amap, y, saturation, N)
            sat += saturated
        r = plant.response(f)
        Q[k], QD[k], ACC[k] = r.q, r.qdot, r.abs_acc
        U[k], Ff[k], Sa[k] = u, f, plant.actuator_forces(f)
        if k + 1 < n:
            plant.step(f, ag[k], ag[k + 1])
    return SimResult(np.arange(n) * dt, Q, QD, ACC, U, Sa, Ff, ag, "evaluation", sat / max(n, 1), True, rho,
                     plant.building, plant.describe())
