"""Benchmark-style evaluation of a design on recorded earthquakes (ROS-free).

For a design ``(p, K)`` on a model the **sampled** closed loop is simulated exactly as the ROS nodes run it
(docs/topic_contract.md, lock-step timing): the structure by :class:`structure_sim.simulation.StructureSimulator`
(exact discretisation, floor forces zero-order hold, ground acceleration first-order hold), the controller by
:func:`active_controller.core.discretise` / :class:`active_controller.core.DiscreteController` (ZOH by default),
the devices by :class:`hybrid_common.actuation.ActuatorMap` (floor forces -> story forces, **device saturation
applied**: brace limits, tendon tension-only pairs, then the plant's physical clip).  Sample ``k`` measures
``y_k``, the command answering it is held over ``[t_k, t_{k+1})``.

Two numerically equivalent paths (same matrices, both from the cores above):

* *linear*: when the sensors are noise-free and no actuator ever leaves its linear range (``|s| <=`` the
  brace limit, tendons: ``|s| / (2 cos theta) <= min(T0, limit - T0)``, checked on the result), the loop is
  linear and is stepped as one closed-loop matrix recursion (fast, ~2 us per sample);
* *stepwise*: otherwise every sample goes through ``StructureSimulator.measure/step/response``,
  ``DiscreteController`` (with the node's saturation feedback) and ``ActuatorMap.command`` / ``clip_physical``,
  exactly the node pipeline.

Criteria (after Ohtori et al. 2004, Spencer et al. 1998 benchmark problems), each computed per record and
scale factor and normalised by the **uncontrolled** building (``p = 0``, ``K = 0``) under the same motion;
the table reports the worst (largest) value over all records and scale factors:

====  ==========================================================================================
J1    peak interstory drift ratio ``max_{t,i} |d_i(t)| / h_i``
J2    peak absolute floor acceleration ``max_{t,i} |qddot_i + a_g|``
J3    peak base shear ``max_t |sum_i m_i (qddot_i + a_g)|`` (masses including added device masses)
J4    RMS ("normed") drift ratio ``max_i ||d_i|| / h_i``, ``||x|| = sqrt(1/t_f int_0^t_f x^2 dt)``
J5    RMS absolute acceleration ``max_i ||qddot_i + a_g||``
J6    RMS base shear
J7    peak actuator (story) force over the seismic weight ``max |s_l| / W``, ``W = G sum m_i`` (not normalised)
J8    peak actuator stroke (story drift at the actuator stories) / uncontrolled peak drift at those stories
J9    peak actuator power ``max_t sum_l |s_l(t) d_l'(t)|`` / (uncontrolled peak drift rate there x ``W``)
====  ==========================================================================================

RMS values use the samples of the run (rectangle rule over ``t_f`` = record duration after time scaling plus
``tail``).  Story heights ``h_i``: ``model.extra['story_heights']`` (a number or one value per story, story 1
first) if present, else 1.0 for normalised and 3.0 m for SI models.  ``G = 9.80665`` in the model's units (for
normalised models the record's m/s^2 values are used as model units, as the simulator node does).

Robustness: the same evaluation on buildings whose story stiffness and damping are each multiplied by
``1 + delta``, ``delta ~ U(-rel, rel)`` (seeded, one draw per story and per quantity), the controller and
devices unchanged.  The perturbed criteria are normalised by the *nominal* uncontrolled building, so they
compare directly with the nominal ones; the true ``||T1||inf`` of the perturbed continuous closed loop is
computed by :func:`hybrid_design.norms.hinf_norm`.

Independent cases (design x record x scale x perturbation) run serially, on a ``dask.distributed.LocalCluster``
(processes, one thread each) or on a running scheduler; every case is a pure function of its inputs and runs
with the same BLAS thread count (:mod:`hybrid_common.blas_threads`), so the numbers are bit-identical whichever
way they are run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from active_controller.core import DiscreteController, discretise, sampled_closed_loop
from hybrid_common.actuation import ActuationError, ActuatorMap
from hybrid_common.blas_threads import numeric_blas_threads
from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.model import BuildingModel, ModelError, check_p_in_box, model_from_dict
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant, structural_matrices
from hybrid_design.norms import hinf_norm, is_stable
from hybrid_design.parallel import parallel_map
from structure_sim.ground_motion import GroundMotionError, load_record, record_names, record_path
from structure_sim.simulation import StructureSimulator

DEFAULT_RECORDS = ("el_centro", "northridge", "loma_prieta", "san_fernando")
DEFAULT_SCALES = (0.5, 1.0, 1.5)
CRITERIA = ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9")
CRITERION_NAMES = {
    "J1": "peak drift ratio", "J2": "peak abs. acceleration", "J3": "peak base shear",
    "J4": "RMS drift ratio", "J5": "RMS abs. acceleration", "J6": "RMS base shear",
    "J7": "peak force / weight", "J8": "peak actuator stroke", "J9": "peak actuator power",
}


class EvaluationError(ValueError):
    """Invalid evaluation input; the message names the field and the allowed range."""


# ----------------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------------


def story_heights(model: BuildingModel) -> np.ndarray:
    """Story heights ``h_i`` (story 1 first): ``model.extra['story_heights']`` or 1.0 (normalised) / 3.0 m (SI)."""
    N = model.n_floors
    raw = model.extra.get("story_heights")
    if raw is None:
        return np.full(N, 1.0 if model.units == "normalised" else 3.0)
    h = np.atleast_1d(np.asarray(raw, dtype=float))
    if h.size == 1:
        h = np.full(N, float(h[0]))
    if h.shape != (N,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise EvaluationError(f"story_heights: expected one positive number or {N} (story 1 first), got {raw!r}")
    return h


@dataclass(frozen=True)
class EvalConfig:
    """Settings shared by all cases.

    ``sample_rate`` (Hz) of the sampled loop; ``time_scale`` multiplies the record time axes (default 1 for SI
    models, 10 for normalised ones, the example of docs/topic_contract.md: it moves El Centro's dominant
    content into the normalised building's modal band); ``duration`` (s after time scaling, 0 = whole record);
    ``tail`` (s) of free vibration after the record; ``method`` ``zoh``/``tustin`` controller discretisation;
    ``saturation`` applies the device limits; ``perturbations`` robustness draws of relative size
    ``perturbation_size`` from ``seed``.
    """

    records: tuple[str, ...] = DEFAULT_RECORDS
    scales: tuple[float, ...] = DEFAULT_SCALES
    sample_rate: float = DEFAULT_SAMPLE_RATE_HZ
    time_scale: float | None = None
    duration: float = 0.0
    tail: float = 0.0
    method: str = "zoh"
    saturation: bool = True
    component: str = "hor1"
    perturbations: int = 0
    perturbation_size: float = 0.10
    seed: int = 0

    def resolved_time_scale(self, model: BuildingModel) -> float:
        if self.time_scale is not None:
            return float(self.time_scale)
        return 10.0 if model.units == "normalised" else 1.0

    def validate(self) -> EvalConfig:
        if not self.records:
            raise EvaluationError("records: need at least one record")
        for r in self.records:
            try:
                record_path(r)  # resolves the aliases; raises for an unknown name
            except GroundMotionError:
                raise EvaluationError(f"records: unknown record {r!r}; allowed: {record_names()}") from None
        if not self.scales:
            raise EvaluationError("scales: need at least one scale factor")
        for s in self.scales:
            if not (math.isfinite(s) and 0 < s <= 100):
                raise EvaluationError(f"scales: every scale factor must be in (0, 100], got {s!r}")
        if not (math.isfinite(self.sample_rate) and 0 < self.sample_rate <= 1e5):
            raise EvaluationError(f"sample_rate: must be in (0, 1e5] Hz, got {self.sample_rate!r}")
        if self.time_scale is not None and not (math.isfinite(self.time_scale) and self.time_scale > 0):
            raise EvaluationError(f"time_scale: must be a finite number > 0, got {self.time_scale!r}")
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise EvaluationError(f"duration: must be >= 0 s (0 = whole record), got {self.duration!r}")
        if not (math.isfinite(self.tail) and self.tail >= 0):
            raise EvaluationError(f"tail: must be >= 0 s, got {self.tail!r}")
        if self.method not in ("zoh", "tustin"):
            raise EvaluationError(f"method: must be 'zoh' or 'tustin', got {self.method!r}")
        if isinstance(self.perturbations, bool) or not 0 <= int(self.perturbations) <= 10000:
            raise EvaluationError(f"perturbations: must be an integer in [0, 10000], got {self.perturbations!r}")
        if not (math.isfinite(self.perturbation_size) and 0 < self.perturbation_size < 1):
            raise EvaluationError(f"perturbation_size: must be in (0, 1), got {self.perturbation_size!r}")
        return self


@dataclass(frozen=True)
class DesignSpec:
    """A design to evaluate: ``p`` (device order) and continuous controller ``K``."""

    name: str
    p: np.ndarray
    controller: Controller
    note: str = ""


def zero_controller(model: BuildingModel) -> Controller:
    return Controller.zero(len(model.control_floors), len(model.sensors))


def perturbed_model(model: BuildingModel, index: int, rel: float = 0.10, seed: int = 0) -> BuildingModel:
    """The building with story stiffness and damping multiplied by ``1 + U(-rel, rel)`` (draw ``index`` >= 1;
    ``index = 0`` is the nominal model).  Deterministic in ``(seed, index)``."""
    if index == 0:
        return model
    rng = np.random.default_rng([int(seed), int(index), 7])
    N = model.n_floors
    fk = 1.0 + rel * rng.uniform(-1.0, 1.0, N)
    fd = 1.0 + rel * rng.uniform(-1.0, 1.0, N)
    data = model.to_dict()
    for j, fl in enumerate(data["floors"]):
        fl["story_stiffness"] = float(fl["story_stiffness"] * fk[j])
        fl["story_damping"] = float(fl["story_damping"] * fd[j])
    data["name"] = f"{model.name}~perturbed{index}"
    return dataclasses.replace(model_from_dict(data), extra=dict(model.extra))


def closed_loop_hinf(model: BuildingModel, p: np.ndarray, K: Controller) -> float:
    """True ``||T1||inf`` of the continuous closed loop (inf when unstable)."""
    cl = closed_loop(standard_plant(build_plant(model), np.asarray(p, float)), K)
    if not is_stable(cl.A):
        return math.inf
    return float(hinf_norm(cl.A, *cl.hinf)[0])


# ----------------------------------------------------------------------------------------------
# Ground motion
# ----------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------
# Sampled closed-loop simulation
# ----------------------------------------------------------------------------------------------


@dataclass
class SimResult:
    """Sampled histories, sample ``k`` at ``t_k = k dt``: ``q``, ``qdot`` (K, N) relative to the ground,
    ``abs_acc`` (K, N), ``u`` (K, n_u) requested design floor forces, ``s`` (K, n_act) achieved actuator story
    forces, ``f`` (K, N) applied floor forces, ``ag`` (K,) ground acceleration.  ``path`` is ``linear`` or
    ``stepwise``; ``saturated`` the fraction of samples where some device limit was active; ``stable`` False
    when the sampled loop is unstable (histories then empty)."""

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
        u = ctrl.output(y)
        if amap is not None:
            if saturation:  # as the node: the applied floor forces fed back into the state (anti-windup)
                cmd = amap.command(u)
                s, _ = amap.clip_physical(cmd.achieved)
                sat += bool(cmd.saturated.any())
                ctrl.advance(y, u, amap.Tc @ cmd.achieved)
            else:
                s = amap.story_forces(u)
                ctrl.advance(y)
            f = amap.floor_forces(s)
        else:
            s, f = np.zeros(0), np.zeros(N)
            ctrl.advance(y)
        U[k], Sa[k], Ff[k] = u, s, f
        if k + 1 < n:
            sim.step(f, ag[k], ag[k + 1])
    return _finish(sim, X, U, Sa, Ff, ag, t, "stepwise", sat / max(n, 1))


def _finish(sim: Any, X: np.ndarray, U: np.ndarray, Sa: np.ndarray, Ff: np.ndarray, ag: np.ndarray, t: np.ndarray,
            path: str, sat: float) -> SimResult:
    N = sim.N
    q, qd = X[:, :N], X[:, N:]
    # abs_acc = M^-1 (f - D qdot - K q), as StructureSimulator.response
    acc = (Ff - qd @ sim.D.T - q @ sim.K.T) @ np.linalg.inv(sim.M).T
    return SimResult(t, q, qd, acc, U, Sa, Ff, ag, path, sat)


# ----------------------------------------------------------------------------------------------
# Criteria
# ----------------------------------------------------------------------------------------------


def _rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def response_peaks(model: BuildingModel, p: np.ndarray, r: SimResult, heights: np.ndarray) -> dict[str, float]:
    """Raw (un-normalised) peak and RMS quantities of one run (model units)."""
    if not r.stable:
        return {k: math.inf for k in ("drift_ratio_peak", "acc_peak", "base_shear_peak", "drift_ratio_rms",
                                      "acc_rms", "base_shear_rms", "force_peak", "stroke_peak", "power_peak",
                                      "drift_rate_act_peak", "top_disp_peak", "drift_peak")}
    M, _, _ = structural_matrices(model, p)
    q = r.q
    d = np.diff(np.hstack([np.zeros((q.shape[0], 1)), q]), axis=1)  # story drifts, story 1 first
    dd = np.diff(np.hstack([np.zeros((q.shape[0], 1)), r.qdot]), axis=1)
    vb = r.abs_acc @ np.diag(M)  # base shear sum_i m_i abs_acc_i
    acts = [a.story - 1 for a in model.actuators] or list(range(model.n_floors))
    d_act, dd_act = d[:, acts], dd[:, acts]
    s = r.s if r.s.size else np.zeros((q.shape[0], len(acts)))
    power = np.sum(np.abs(s * dd_act), axis=1) if s.shape[1] == len(acts) else np.zeros(q.shape[0])
    mx = (lambda a: float(np.max(np.abs(a))) if a.size else 0.0)  # noqa: E731
    return {
        "drift_ratio_peak": mx(d / heights),
        "acc_peak": mx(r.abs_acc),
        "base_shear_peak": mx(vb),
        "drift_ratio_rms": float(np.max(_rms(d) / heights)),
        "acc_rms": float(np.max(_rms(r.abs_acc))),
        "base_shear_rms": float(_rms(vb)),
        "force_peak": mx(s),
        "stroke_peak": mx(d_act),
        "power_peak": mx(power),
        "drift_rate_act_peak": mx(dd_act),
        "top_disp_peak": mx(q[:, -1]),
        "drift_peak": mx(d),
    }


def normalised_criteria(peaks: dict[str, float], unc: dict[str, float], weight: float) -> dict[str, float]:
    """J1..J9 of one run from its raw peaks and those of the uncontrolled building under the same motion."""
    def ratio(a: float, b: float) -> float:
        if not math.isfinite(a):
            return math.inf
        return a / b if b > 0 else (0.0 if a == 0 else math.inf)

    return {
        "J1": ratio(peaks["drift_ratio_peak"], unc["drift_ratio_peak"]),
        "J2": ratio(peaks["acc_peak"], unc["acc_peak"]),
        "J3": ratio(peaks["base_shear_peak"], unc["base_shear_peak"]),
        "J4": ratio(peaks["drift_ratio_rms"], unc["drift_ratio_rms"]),
        "J5": ratio(peaks["acc_rms"], unc["acc_rms"]),
        "J6": ratio(peaks["base_shear_rms"], unc["base_shear_rms"]),
        "J7": ratio(peaks["force_peak"], weight),
        "J8": ratio(peaks["stroke_peak"], unc["stroke_peak"]),
        "J9": ratio(peaks["power_peak"], unc["drift_rate_act_peak"] * weight),
    }


def seismic_weight(model: BuildingModel, p: np.ndarray | None = None) -> float:
    M, _, _ = structural_matrices(model, p)
    return float(G_STD * np.trace(M))


# ----------------------------------------------------------------------------------------------
# Cases and their execution (serial or Dask)
# ----------------------------------------------------------------------------------------------


def run_case(job: dict[str, Any]) -> dict[str, Any]:
    """One independent case (a pure function of ``job``; runs in a Dask worker or in-process)."""
    t0 = time.perf_counter()
    model = model_from_dict(job["model"])
    model = dataclasses.replace(model, extra=dict(job.get("extra", {})))
    K = Controller(*(np.asarray(job["K"][k], dtype=float) for k in ("Ac", "Bc", "Cc", "Dc")))
    p = np.asarray(job["p"], dtype=float)
    dt = 1.0 / job["sample_rate"]
    ag = ground_acceleration(job["record"], job["scale"], dt, job["time_scale"], job["duration"], job["tail"],
                             job["component"])
    r = simulate_closed_loop(model, p, K, ag, dt, job["method"], job["saturation"],
                             job.get("force_stepwise", False))
    out = {k: job[k] for k in ("design", "record", "scale", "perturbation")}
    out.update(response_peaks(model, p, r, np.asarray(job["heights"], float)))
    out.update({"path": r.path, "saturated_fraction": r.saturated, "stable": r.stable,
                "spectral_radius": r.spectral_radius, "n_samples": int(ag.size), "wall_s": time.perf_counter() - t0})
    if job.get("keep_history"):
        out["history"] = r
    return out


def _controller_dict(K: Controller) -> dict[str, np.ndarray]:
    return {"Ac": np.asarray(K.Ac), "Bc": np.asarray(K.Bc), "Cc": np.asarray(K.Cc), "Dc": np.asarray(K.Dc)}


def make_jobs(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig) -> list[dict[str, Any]]:
    """All cases: the uncontrolled building and every design, nominal and perturbed, x records x scales."""
    heights = story_heights(model).tolist()
    ts = cfg.resolved_time_scale(model)
    base = {"sample_rate": float(cfg.sample_rate), "time_scale": ts, "duration": float(cfg.duration),
            "tail": float(cfg.tail), "component": cfg.component, "method": cfg.method,
            "saturation": bool(cfg.saturation), "heights": heights, "extra": dict(model.extra)}
    unc = DesignSpec("uncontrolled", np.zeros(len(model.devices)), zero_controller(model))
    jobs = []
    for i in range(int(cfg.perturbations) + 1):
        mdict = perturbed_model(model, i, cfg.perturbation_size, cfg.seed).to_dict()
        for d in ([unc] if i == 0 else []) + list(designs):
            for rec in cfg.records:
                for sc in cfg.scales:
                    jobs.append(dict(base, model=mdict, design=d.name, p=np.asarray(d.p, float).tolist(),
                                     K=_controller_dict(d.controller), record=rec, scale=float(sc), perturbation=i))
    return jobs


def run_jobs(jobs: list[dict[str, Any]], scheduler: str = "local", n_workers: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run cases ``serial``-ly, on a fresh ``LocalCluster`` (``local``: processes, ``n_workers`` = cores, one
    thread each) or on the Dask scheduler at ``scheduler`` (an address like ``tcp://host:8786``).  Results come
    back in job order."""
    return parallel_map(run_case, jobs, scheduler, n_workers,
                        None if progress is None else (lambda i, n, _r: progress(i, n)))


# ----------------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------------


@dataclass
class Evaluation:
    """Outcome: per-case rows (raw peaks + J), the nominal table and the robustness table (one row per design)."""

    model: str
    units: str
    config: dict[str, Any]
    designs: dict[str, dict[str, Any]]
    cases: list[dict[str, Any]]
    table: list[dict[str, Any]]
    robust_table: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        cases = [{k: v for k, v in c.items() if k != "history"} for c in self.cases]
        return {"model": self.model, "units": self.units, "config": self.config, "designs": self.designs,
                "table": self.table, "robust_table": self.robust_table, "cases": cases, "wall_s": self.wall_s}


def _worst(rows: list[dict[str, Any]]) -> dict[str, float]:
    return {j: float(max(r[j] for r in rows)) for j in CRITERIA}


def assemble(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig,
             results: list[dict[str, Any]], hinf: dict[tuple[str, int], float]) -> Evaluation:
    """Normalise every case by the nominal uncontrolled run of the same record and scale; build the tables."""
    unc = {(r["record"], r["scale"]): r for r in results if r["design"] == "uncontrolled"}
    W = seismic_weight(model)
    for r in results:
        r.update(normalised_criteria(r, unc[(r["record"], r["scale"])], W))
    names = ["uncontrolled"] + [d.name for d in designs]
    table, robust = [], []
    for name in names:
        nom = [r for r in results if r["design"] == name and r["perturbation"] == 0]
        row = {"design": name, **_worst(nom), "hinf": hinf.get((name, 0), math.nan),
               "saturated_fraction": float(max(r["saturated_fraction"] for r in nom))}
        table.append(row)
        if cfg.perturbations and name != "uncontrolled":
            pert = [r for r in results if r["design"] == name and r["perturbation"] > 0]
            worst = _worst(pert)
            hs = [hinf[(name, i)] for i in range(1, cfg.perturbations + 1)]
            rrow = {"design": name, **worst, "hinf_nominal": row["hinf"], "hinf_worst": float(max(hs)),
                    "hinf_ratio": float(max(hs) / row["hinf"]) if row["hinf"] > 0 else math.nan,
                    "J1_ratio": worst["J1"] / row["J1"] if row["J1"] > 0 else math.nan,
                    "J2_ratio": worst["J2"] / row["J2"] if row["J2"] > 0 else math.nan,
                    "unstable_draws": int(sum(1 for h in hs if not math.isfinite(h)))}
            robust.append(rrow)
    config = {"records": list(cfg.records), "scales": list(cfg.scales), "sample_rate": cfg.sample_rate,
              "time_scale": cfg.resolved_time_scale(model), "duration": cfg.duration, "tail": cfg.tail,
              "method": cfg.method, "saturation": cfg.saturation, "component": cfg.component,
              "perturbations": cfg.perturbations, "perturbation_size": cfg.perturbation_size, "seed": cfg.seed,
              "story_heights": story_heights(model).tolist(), "seismic_weight": W}
    dinfo = {d.name: {"p": model.p_to_dict(d.p), "controller_states": int(d.controller.Ac.shape[0]),
                      "hinf_nominal": hinf.get((d.name, 0), math.nan), "note": d.note} for d in designs}
    return Evaluation(model.name, model.units, config, dinfo, results, table, robust)


def evaluate(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig | None = None,
             scheduler: str = "local", n_workers: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> Evaluation:
    """Evaluate ``designs`` (plus the uncontrolled building) on ``model``; see the module docstring."""
    t0 = time.perf_counter()
    cfg = (cfg or EvalConfig()).validate()
    names = [d.name for d in designs]
    if len(set(names)) != len(names) or "uncontrolled" in names:
        raise EvaluationError(f"designs: names must be unique and not 'uncontrolled', got {names}")
    for d in designs:
        try:
            check_p_in_box(model, d.p)
        except ModelError as exc:
            raise EvaluationError(f"design {d.name!r}: {exc}") from None
    jobs = make_jobs(model, designs, cfg)
    results = run_jobs(jobs, scheduler, n_workers, progress)
    with numeric_blas_threads():
        hinf: dict[tuple[str, int], float] = {("uncontrolled", 0): closed_loop_hinf(
            model, np.zeros(len(model.devices)), zero_controller(model))}
        for i in range(int(cfg.perturbations) + 1):
            pm = perturbed_model(model, i, cfg.perturbation_size, cfg.seed)
            for d in designs:
                hinf[(d.name, i)] = closed_loop_hinf(pm, d.p, d.controller)
    ev = assemble(model, designs, cfg, results, hinf)
    ev.wall_s = time.perf_counter() - t0
    return ev


def histories(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig, record: str,
              scale: float = 1.0) -> dict[str, SimResult]:
    """Time histories of the uncontrolled building and each design under one record (nominal model), in-process."""
    cfg = cfg.validate()
    dt = 1.0 / cfg.sample_rate
    ag = ground_acceleration(record, scale, dt, cfg.resolved_time_scale(model), cfg.duration, cfg.tail,
                             cfg.component)
    with numeric_blas_threads():  # the same numbers as the cases of run_jobs
        out = {"uncontrolled": simulate_closed_loop(model, np.zeros(len(model.devices)), zero_controller(model), ag,
                                                    dt, cfg.method, cfg.saturation)}
        for d in designs:
            out[d.name] = simulate_closed_loop(model, d.p, d.controller, ag, dt, cfg.method, cfg.saturation)
    return out


def format_table(ev: Evaluation) -> str:
    """Plain-text tables (nominal and, if any, robustness)."""
    lines = [f"{ev.model} ({ev.units}): worst over records {ev.config['records']} x scales {ev.config['scales']}; "
             f"{ev.config['sample_rate']:g} Hz sampled loop, time scale {ev.config['time_scale']:g}, "
             f"saturation {'on' if ev.config['saturation'] else 'off'}"]
    head = f"{'design':<14}" + "".join(f"{j:>9}" for j in CRITERIA) + f"{'||T1||inf':>12}{'sat':>7}"
    lines += [head, "-" * len(head)]
    for r in ev.table:
        lines.append(f"{r['design']:<14}" + "".join(f"{r[j]:9.4f}" for j in CRITERIA)
                     + f"{r['hinf']:12.5g}{r['saturated_fraction']:7.3f}")
    lines.append("; ".join(f"{j} {CRITERION_NAMES[j]}" for j in CRITERIA))
    if ev.robust_table:
        lines += ["", f"robustness: {ev.config['perturbations']} draws, story stiffness and damping x "
                      f"(1 +- {ev.config['perturbation_size']:g}) (seed {ev.config['seed']}); J normalised by the "
                      "nominal uncontrolled building"]
        head = (f"{'design':<14}" + "".join(f"{j:>9}" for j in CRITERIA)
                + f"{'T1 nom':>10}{'T1 worst':>10}{'T1 x':>7}{'J1 x':>7}{'unst':>5}")
        lines += [head, "-" * len(head)]
        for r in ev.robust_table:
            lines.append(f"{r['design']:<14}" + "".join(f"{r[j]:9.4f}" for j in CRITERIA)
                         + f"{r['hinf_nominal']:10.4g}{r['hinf_worst']:10.4g}{r['hinf_ratio']:7.3f}"
                         + f"{r['J1_ratio']:7.3f}{r['unstable_draws']:5d}")
    return "\n".join(lines)
