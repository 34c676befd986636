"""Benchmark-style evaluation of a design on recorded earthquakes (ROS-free).

For a design ``(p, K)`` on a model the **sampled** closed loop is simulated exactly as the ROS nodes run it
(docs/topic_contract.md, lock-step timing): the structure by :class:`structure_sim.simulation.StructureSimulator`
(exact discretisation, floor forces zero-order hold, ground acceleration first-order hold), the controller by
:func:`hybrid_common.discretisation.discretise` / :class:`active_controller.discrete_controller.DiscreteController`
(ZOH by default),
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

Evaluation model (``EvalConfig.evaluation_model``, docs/evaluation_model.md): every design and the uncontrolled
building also run on the exact sampled plant of an evaluation model (the building as it is, its sensors,
actuators, delay and table; :func:`~hybrid_testbed.eval_simulation.simulate_on_evaluation_plant`), for the
building as the file gives it and for ``evaluation_draws`` more random draws of it.  There the criteria are
normalised by the uncontrolled run of the *same* evaluation building (what control really achieves on it), and the
share of the designed reduction that survives is ``kept = (1 - J_evaluation) / (1 - J_design)`` per record and
scale (1: all of it; the table gives the smallest, ``nan`` when the design model shows no reduction).

Independent cases (design x record x scale x perturbation) run serially, on a ``dask.distributed.LocalCluster``
(processes, one thread each) or on a running scheduler; every case is a pure function of its inputs and runs
with the same BLAS thread count (:mod:`hybrid_common.blas_threads`), so the numbers are bit-identical whichever
way they are run.

Modules: inputs :mod:`~hybrid_testbed.eval_config`, the run :mod:`~hybrid_testbed.eval_simulation`, criteria
:mod:`~hybrid_testbed.eval_criteria`, robustness draws :mod:`~hybrid_testbed.eval_perturbation`, cases and Dask
:mod:`~hybrid_testbed.eval_jobs`; this module assembles the tables (:func:`evaluate`, :func:`format_table`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hybrid_common.blas_threads import numeric_blas_threads
from hybrid_common.evaluation_model import load_evaluation_model, resolve_building
from hybrid_common.model import BuildingModel, ModelError, check_p_in_box

from .eval_config import DesignSpec, EvalConfig, EvaluationError, zero_controller
from .eval_criteria import CRITERIA, CRITERION_NAMES, normalised_criteria, seismic_weight, story_heights
from .eval_jobs import DESIGN_PLANT, EVALUATION_PLANT, make_jobs, run_jobs
from .eval_perturbation import closed_loop_hinf, perturbed_model
from .eval_simulation import SimResult, ground_acceleration, simulate_closed_loop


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
    evaluation_table: list[dict[str, Any]] = field(default_factory=list)
    evaluation: dict[str, Any] | None = None  # the evaluation model: name and the building of draw 0

    def to_dict(self) -> dict[str, Any]:
        cases = [{k: v for k, v in c.items() if k != "history"} for c in self.cases]
        return {"model": self.model, "units": self.units, "config": self.config, "designs": self.designs,
                "table": self.table, "robust_table": self.robust_table, "evaluation": self.evaluation,
                "evaluation_table": self.evaluation_table, "cases": cases, "wall_s": self.wall_s}


def _worst(rows: list[dict[str, Any]]) -> dict[str, float]:
    return {j: float(max(r[j] for r in rows)) for j in CRITERIA}


def assemble(model: BuildingModel, designs: Sequence[DesignSpec], cfg: EvalConfig,
             results: list[dict[str, Any]], hinf: dict[tuple[str, int], float]) -> Evaluation:
    """Normalise every case by the nominal uncontrolled run of the same record and scale (on an evaluation plant:
    of the same building draw); build the tables."""
    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        return r.get("plant", DESIGN_PLANT), r.get("draw", 0), r["record"], r["scale"]

    unc = {key(r): r for r in results if r["design"] == "uncontrolled" and r["perturbation"] == 0}
    W = seismic_weight(model)
    for r in results:
        r.update(normalised_criteria(r, unc[key(r)], W))
    design_results = [r for r in results if r.get("plant", DESIGN_PLANT) == DESIGN_PLANT]
    names = ["uncontrolled"] + [d.name for d in designs]
    table, robust = [], []
    for name in names:
        nom = [r for r in design_results if r["design"] == name and r["perturbation"] == 0]
        nominal = _worst(nom)
        hinf_nominal = hinf.get((name, 0), math.nan)
        row = {"design": name, **nominal, "hinf": hinf_nominal,
               "saturated_fraction": float(max(r["saturated_fraction"] for r in nom))}
        table.append(row)
        if cfg.perturbations and name != "uncontrolled":
            pert = [r for r in design_results if r["design"] == name and r["perturbation"] > 0]
            worst = _worst(pert)
            hs = [hinf[(name, i)] for i in range(1, cfg.perturbations + 1)]
            rrow = {"design": name, **worst, "hinf_nominal": hinf_nominal, "hinf_worst": float(max(hs)),
                    "hinf_ratio": float(max(hs) / hinf_nominal) if hinf_nominal > 0 else math.nan,
                    "J1_ratio": worst["J1"] / nominal["J1"] if nominal["J1"] > 0 else math.nan,
                    "J2_ratio": worst["J2"] / nominal["J2"] if nominal["J2"] > 0 else math.nan,
                    "unstable_draws": int(sum(1 for h in hs if not math.isfinite(h)))}
            robust.append(rrow)
    config = {"records": list(cfg.records), "scales": list(cfg.scales), "sample_rate": cfg.sample_rate,
              "time_scale": cfg.resolved_time_scale(model), "duration": cfg.duration, "tail": cfg.tail,
              "method": cfg.method, "saturation": cfg.saturation, "component": cfg.component,
              "perturbations": cfg.perturbations, "perturbation_size": cfg.perturbation_size, "seed": cfg.seed,
              "story_heights": story_heights(model).tolist(), "seismic_weight": W,
              "evaluation_model": cfg.evaluation_model, "evaluation_draws": cfg.evaluation_draws}
    dinfo = {d.name: {"p": model.p_to_dict(d.p), "controller_states": int(d.controller.Ac.shape[0]),
                      "hinf_nominal": hinf.get((d.name, 0), math.nan), "note": d.note} for d in designs}
    ev = Evaluation(model.name, model.units, config, dinfo, results, table, robust)
    ev.evaluation_table = _evaluation_table(results, [d.name for d in designs])
    return ev


def _kept(j_eval: float, j_design: float) -> float:
    """The share of the designed reduction ``1 - J_design`` that survives as ``1 - J_eval`` (nan: none designed)."""
    if not (math.isfinite(j_eval) and math.isfinite(j_design)):
        return -math.inf if not math.isfinite(j_eval) else math.nan
    return (1.0 - j_eval) / (1.0 - j_design) if j_design < 1.0 else math.nan


def _evaluation_table(results: list[dict[str, Any]], names: list[str]) -> list[dict[str, Any]]:
    """Per design: the criteria on the evaluation plant (worst over records and scales, draw 0), the design
    model's ``J1``/``J2`` beside them, the smallest share of the designed peak-drift / peak-acceleration reduction
    kept, and over the random draws the worst ``J1``, the smallest share kept and the unstable draws.  Each
    evaluation case gets its ``J1_design``, ``J2_design``, ``drift_reduction_kept`` and ``accel_reduction_kept``."""
    evals = [r for r in results if r.get("plant") == EVALUATION_PLANT]
    if not evals:
        return []
    design = {(r["design"], r["record"], r["scale"]): r for r in results
              if r.get("plant", DESIGN_PLANT) == DESIGN_PLANT and r["perturbation"] == 0}
    for r in evals:
        d = design[(r["design"], r["record"], r["scale"])]
        r.update(J1_design=d["J1"], J2_design=d["J2"], drift_reduction_kept=_kept(r["J1"], d["J1"]),
                 accel_reduction_kept=_kept(r["J2"], d["J2"]))
    rows = []
    for name in names:
        own = [r for r in evals if r["design"] == name and r["draw"] == 0]
        row = {"design": name, **_worst(own),
               "J1_design": float(max(r["J1_design"] for r in own)),
               "J2_design": float(max(r["J2_design"] for r in own)),
               "drift_reduction_kept": float(min(r["drift_reduction_kept"] for r in own)),
               "accel_reduction_kept": float(min(r["accel_reduction_kept"] for r in own)),
               "stable": all(r["stable"] for r in own),
               "saturated_fraction": float(max(r["saturated_fraction"] for r in own))}
        draws = [r for r in evals if r["design"] == name and r["draw"] > 0]
        if draws:
            row.update(J1_draws_worst=float(max(r["J1"] for r in draws)),
                       drift_reduction_kept_draws=float(min(r["drift_reduction_kept"] for r in draws)),
                       unstable_draws=len({r["draw"] for r in draws if not r["stable"]}))
        rows.append(row)
    return rows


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
    evaluation = None
    if cfg.evaluation_model:
        evm = load_evaluation_model(cfg.evaluation_model)
        try:
            _, building = resolve_building(evm, model)
        except ModelError as exc:
            raise EvaluationError(f"evaluation_model: {exc}") from None
        evaluation = {"name": evm.name, "source": cfg.evaluation_model, "building": building,
                      "draws": int(cfg.evaluation_draws), "delay_s": evm.delay, "actuator_order": evm.actuators.order,
                      "table_order": evm.table.order}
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
    ev.evaluation = evaluation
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
    if ev.evaluation_table:
        e = ev.evaluation or {}
        lines += ["", f"on evaluation model {e.get('name')} ({e.get('delay_s', 0) * 1e3:g} ms delay, actuators of "
                      f"order {e.get('actuator_order')}, table of order {e.get('table_order')}): J normalised by the "
                      "uncontrolled evaluation building; kept = (1 - J) / (1 - J on the design model), the "
                      "smallest over records and scales"
                  + (f"; {e['draws']} random building draws" if e.get("draws") else "")]
        draws = any("J1_draws_worst" in r for r in ev.evaluation_table)
        head = (f"{'design':<14}" + "".join(f"{j:>9}" for j in CRITERIA) + f"{'J1 design':>10}{'drift kept':>11}"
                + f"{'acc kept':>9}{'stable':>7}" + (f"{'J1 draws':>9}{'kept draws':>11}{'unst':>5}" if draws else ""))
        lines += [head, "-" * len(head)]
        for r in ev.evaluation_table:
            line = (f"{r['design']:<14}" + "".join(f"{r[j]:9.4f}" for j in CRITERIA) + f"{r['J1_design']:10.4f}"
                    + f"{100 * r['drift_reduction_kept']:10.1f}%{100 * r['accel_reduction_kept']:8.1f}%"
                    + f"{'yes' if r['stable'] else 'NO':>7}")
            if draws:
                line += (f"{r['J1_draws_worst']:9.4f}{100 * r['drift_reduction_kept_draws']:10.1f}%"
                         f"{r['unstable_draws']:5d}")
            lines.append(line)
    return "\n".join(lines)
