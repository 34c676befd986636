"""The report of a testbed run: the JSON summary (``--json``, ``summary.json``) and the printed table."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.actuation import ActuatorMap
from hybrid_common.design_io import Design
from hybrid_common.errors import ExitCode, interrupted_exit_code, signal_name
from hybrid_common.evaluation_model import load_evaluation_model

from . import testbed_summary as tsum
from .children import installed_p
from .live_feed import live_addresses
from .prediction import Prediction, predict
from .run import RunResult
from .testbed_config import TestbedConfig


@dataclass(frozen=True)
class MeasuredGroundMotion:
    """DAQ mode: the ground motion is what the DAQ measured (``ground.acceleration`` of the bridge's record)."""

    name: str
    pga: float


@dataclass
class ReportInput:
    """Everything the report is made of."""

    cfg: TestbedConfig
    design: Design
    design_path: Path
    ground_motion: Any  # structure_sim.ground_motion.GroundMotion
    ag: np.ndarray  # the sampled ground acceleration of the run
    result: RunResult
    workdir: Path

    @property
    def dt(self) -> float:
        return 1.0 / self.cfg.sample_rate


def _ground_error(recorded: tsum.RecordedRun | None, ag: np.ndarray) -> float | None:
    """Largest difference between the recorded and the offline ground acceleration (model units)."""
    if recorded is None or recorded.n != ag.size:
        return None
    ok = np.isfinite(recorded.ground_accel)
    return float(np.max(np.abs(recorded.ground_accel[ok] - ag[ok]))) if ok.any() else None


def _saturated_samples(recorded: tsum.RecordedRun | None, design: Design) -> int | None:
    """Samples with an actuator at its force limit."""
    if recorded is None or not recorded.n:
        return None
    lim = ActuatorMap(design.model).max_story_force
    s = recorded.story_forces[np.all(np.isfinite(recorded.story_forces), axis=1)]
    return int(np.sum(np.any(np.abs(s) >= lim * (1 - 1e-9), axis=1)))


def check_complete(ri: ReportInput) -> bool:
    """Whether the plant record holds every sample of the run; adds the failures that say what is missing."""
    recorded, res, cfg = ri.result.recorded, ri.result, ri.cfg
    if not res.started or res.pretest.get("refused"):  # a start-up failure or a refusal: its own message says it
        pass
    elif recorded is None or not recorded.record_file:
        res.failures.append("no plant record: the plant wrote no full-rate record (all "
                            f"{ri.ag.size} samples missing)")
    elif not recorded.complete():
        res.failures.append(f"plant record incomplete: {recorded.missing_samples()} of {ri.ag.size} samples missing "
                            f"({', '.join(f'{k} {v}' for k, v in recorded.missing.items())}) in {recorded.record_file}")
    if cfg.record and not res.recording:
        res.failures.append(f"--record: no recording written to {cfg.record}")
    return recorded is not None and bool(recorded.record_file) and recorded.n == ri.ag.size and recorded.complete()


def run_section(ri: ReportInput, complete: bool) -> dict[str, Any]:
    """``summary["run"]``: completeness, wall time, the plant's facts, the recording and the failures."""
    recorded, res = ri.result.recorded, ri.result
    sim_s = (ri.ag.size - 1) * ri.dt
    return {"complete": bool(complete), "recorded_samples": 0 if recorded is None else recorded.n,
            "missing": {} if recorded is None else recorded.missing,
            "monitoring_missing": {} if recorded is None else recorded.monitoring_missing,
            "record_file": (recorded.record_file or None) if recorded is not None else None, "wall_s": res.wall_s,
            "real_time_factor": (res.facts.get("realtime", {}).get("plant_real_time_factor") if ri.cfg.plant == "daq"
                                 else float(sim_s / res.wall_s) if res.wall_s > 0 else None),
            "ground_accel_max_error": _ground_error(recorded, ri.ag),
            "saturated_samples": _saturated_samples(recorded, ri.design),
            "exit_codes": res.exit_codes, **res.facts, "cpu_affinity": res.cpu_affinity,
            "recording": res.recording or None, "failures": res.failures}


def prediction_of(ri: ReportInput, complete: bool) -> Prediction | None:
    """The design model driven by the recorded ground acceleration and applied forces
    (:func:`hybrid_testbed.prediction.predict`), when the plant record is complete; else None."""
    rec = ri.result.recorded
    if not (ri.result.started and complete and rec is not None):
        return None
    return predict(ri.design.model, installed_p(ri.cfg, ri.design), rec, ri.dt)  # the applied forces hold the rest


def build_summary(ri: ReportInput, rows: dict[str, dict[str, float]], complete: bool,
                  predicted: Prediction | None = None) -> dict[str, Any]:
    """The machine-readable summary of the run (``--json``); ``prediction_nrmse``: the drift NRMSE per story of
    the predicted row (:mod:`hybrid_testbed.prediction`; None without a complete record)."""
    cfg, design, ag = ri.cfg, ri.design, ri.ag
    return {
        "config": cfg.name, "config_source": cfg.source, "model": design.model.name, "units": design.model.units,
        "design": {"file": str(ri.design_path), "design_id": design.design_id, "mode": design.data.get("mode"),
                   "gamma1": design.gamma1, "p": design.model.p_to_dict(design.p),
                   "controller_states": int(design.controller.Ac.shape[0])},
        "ground_motion": {"name": ri.ground_motion.name, "pga": float(np.max(np.abs(ag))) if ag.size else 0.0,
                          **cfg.sim_ground_params()},
        "plant": cfg.plant, "evaluation_model": cfg.evaluation_model or None,
        "sample_rate": cfg.sample_rate, "lockstep": cfg.lockstep, "samples": int(ag.size),
        "duration": float(max(0, ag.size - 1) * ri.dt),
        "rows": rows, "reduction_vs_uncontrolled": tsum.reductions(rows),
        "prediction_nrmse": None if predicted is None else [float(v) for v in predicted.nrmse],
        "passive": passive_section(ri), "arm": cfg.arm,
        "live": live_addresses(cfg.live, cfg.live_page) if cfg.live else None,  # hybrid-live's two addresses
        **pretest_section(ri.result),
        "run": run_section(ri, complete),
    }


def passive_section(ri: ReportInput) -> dict[str, Any]:
    """``summary["passive"]``: ``mode`` (installed / emulated), ``devices`` (the design's passive devices with a
    value, by name, model units: what the operator installs, or what the actuators emulate) and, emulated, the
    controller's ``emulation`` facts (stories, limit, samples_limited, peak)."""
    m, p = ri.design.model, ri.design.p
    out: dict[str, Any] = {"mode": ri.cfg.passive,
                           "devices": {n: float(v) for n, v in m.p_to_dict(p).items() if float(v) != 0.0}}
    if ri.cfg.passive == "emulated":
        out["emulation"] = ri.result.facts.get("passive_emulation")
    return out


def passive_line(section: dict[str, Any]) -> str:
    """The report's line on the passive devices."""
    devices = ", ".join(f"{n} = {v:.6g}" for n, v in section["devices"].items()) or "none"
    if section["mode"] == "installed":
        return f"passive devices installed (the operator installs): {devices}"
    return f"passive devices emulated by the actuators (the building is bare): {devices}"


def pretest_section(res: RunResult) -> dict[str, Any]:
    """``checks`` (``{name, value, limit, ok, reason}``), ``tare`` (``{channel: offset}``), ``noise_floor``,
    ``refused`` ('' or the reason) and ``end_reason`` of a DAQ-mode run (other plants: no checks, no tare), and of any
    run ``armed_at_sample`` / ``disarmed_at_sample`` (the plant's sample index -- the DAQ's in bridge and DAQ mode --
    of the first armed and the first disarmed command, from the plant's arming gate: ``facts["arming"]``)."""
    pt, arming = res.pretest or {}, res.facts.get("arming") or {}
    return {"checks": pt.get("checks") or [], "tare": pt.get("tare") or {}, "noise_floor": pt.get("noise_floor") or {},
            "armed_at_sample": arming.get("armed_at_sample"), "disarmed_at_sample": arming.get("disarmed_at_sample"),
            "refused": pt.get("refused") or "", "end_reason": pt.get("end_reason") or ""}


def checks_line(summary: dict[str, Any]) -> str:
    """The pre-test checks in one line (DAQ mode), and the tare's largest offset."""
    checks = summary.get("checks") or []
    parts = [f"{c['name']} {'ok' if c['ok'] else 'FAILED'}" for c in checks]
    tare = summary.get("tare") or {}
    worst = max(tare, key=lambda n: abs(tare[n])) if tare else None
    return (f"pre-test checks: {', '.join(parts) or 'none'}"
            + (f"; tare of {len(tare)} channels, largest {worst} {tare[worst]:.4g}" if worst else "")
            + (f"; armed at DAQ sample {summary['armed_at_sample']}" if summary.get("armed_at_sample") is not None
               else ""))


def prediction_line(nrmse: list[float | None] | None) -> str:
    """The predicted row's error in one line: drift NRMSE per story (``?``: not finite)."""
    if nrmse is None:
        return "predicted row: none (no complete plant record)"
    vals = " ".join("?" if v is None or not np.isfinite(v) else f"{v:.3g}" for v in nrmse)
    return ("predicted row: the design model (design p) driven by the recorded a_g and applied forces; drift NRMSE "
            f"per story (RMS error / RMS measured drift) {vals}")


def print_table(ri: ReportInput, summary: dict[str, Any], rows: dict[str, dict[str, float]]) -> None:
    """The human-readable report on stdout."""
    cfg, design, res = ri.cfg, ri.design, ri.result
    print(f"{design.model.name}: {ri.ground_motion.name}, PGA {summary['ground_motion']['pga']:.4g} "
          f"{'m/s^2' if design.model.units == 'SI' else '(normalised)'}, {summary['duration']:g} s at "
          f"{cfg.sample_rate:g} Hz; design {design.design_id} ({design.data.get('mode')}, gamma1 "
          f"{design.gamma1:g})")
    if rows:
        print(tsum.format_table(rows, design.model.units))
    if summary.get("checks"):
        print(checks_line(summary))
    if summary.get("refused"):
        print(f"run refused: {summary['refused']} (no force was commanded)")
        return
    if not res.started:
        print("hybrid row: none (the run did not start)")
        return
    rtf = summary["run"]["real_time_factor"]
    source = {"bridge": "the control PC's record (testbed-bridge; the fake DAQ behind it)",
              "daq": "the control PC's record (testbed-bridge)"}.get(cfg.plant, "the plant's record (sim)")
    print(f"hybrid row: {source}, "
          f"{summary['run']['recorded_samples']} samples, {res.wall_s:.1f} wall s ({rtf:.2f} x real time)"
          if rtf else "")
    print(passive_line(summary["passive"]))
    ran = summary["run"].get("evaluation_model")
    if cfg.evaluation_model:
        print(f"evaluation model {cfg.evaluation_model}: the plant ran "
              f"{ran['evaluation_model'] if ran else '? (its summary does not say)'}; the uncontrolled and passive "
              "rows are on its plant too")
    print(prediction_line(summary["prediction_nrmse"]))
    print(realtime_line(summary["run"].get("realtime") or {}))
    if res.recording:
        print(f"recording: {res.recording} (MCAP; hybrid-record)")


def _num(v: Any, fmt: str = "g") -> str:
    return "?" if v is None else format(v, fmt)


def realtime_line(rt: dict[str, Any]) -> str:
    """``run.realtime`` in one line (``?``: not reported)."""
    lat = rt.get("controller_latency_us") or {}
    frac = rt.get("on_time_fraction")
    return (f"real time: {_num(rt.get('samples'))} samples, commands on time {_num(rt.get('commands_on_time'))} "
            f"({'?' if frac is None else f'{100 * frac:.2f} %'}), late {_num(rt.get('commands_late'))}, missing "
            f"{_num(rt.get('commands_missing'))}, max command age {_num(rt.get('max_command_age_samples'))} samples, "
            f"{_num(rt.get('safe_hold_episodes'))} safe holds; plant {_num(rt.get('plant_real_time_factor'), '.3g')} x "
            f"real time, CPU {_num(rt.get('plant_cpu_percent'), '.3g')} %; controller latency p50/p99/max "
            f"{_num(lat.get('p50'), '.0f')}/{_num(lat.get('p99'), '.0f')}/{_num(lat.get('max'), '.0f')} us, CPU "
            f"{_num(rt.get('controller_cpu_percent'), '.3g')} %"
            + (f"; host-late {rt['host_late']}, DAQ-late {_num(rt.get('daq_late'))} (the control PC's record)"
               if rt.get("host_late") is not None else ""))


def write_outputs(ri: ReportInput, summary: dict[str, Any]) -> None:
    """``--out``: the recorded run (NPZ, CSV) and ``summary.json``."""
    recorded = ri.result.recorded
    if recorded is not None:
        npz, csvp = recorded.save(ri.workdir)
        summary["run"]["files"] = {"npz": str(npz), "csv": str(csvp)}
    (ri.workdir / "summary.json").write_text(json.dumps(tsum.to_jsonable(summary), indent=2))


def report(ri: ReportInput, as_json: bool, write_files: bool, log: Callable[[str], None]) -> int:
    """Print (and with ``write_files`` write) the report; returns the exit code."""
    res, cfg = ri.result, ri.cfg
    if res.interrupted:
        code = interrupted_exit_code(res.signum)
        log(f"run interrupted by {signal_name(res.signum)}; no summary"
            + (f"; recording (up to the interruption) written to {res.recording}" if res.recording else "")
            + f"; exit {int(code)}")
        return code
    child_failed = bool(res.failures)  # before the completeness check adds its own
    refused = bool(res.pretest.get("refused"))
    complete = check_complete(ri) and not refused
    if cfg.lockstep and res.facts.get("lockstep_timeouts", 0):
        log(f"warning: {res.facts['lockstep_timeouts']} lock-step timeouts (the sim held the force without an answer)")
    predicted = prediction_of(ri, complete)
    evaluation = load_evaluation_model(cfg.evaluation_model) if cfg.evaluation_model else None
    rows = ({} if not ri.ag.size else
            tsum.summary_rows(ri.design.model, ri.design.p, ri.ag, ri.dt, res.recorded if res.started else None,
                              predicted, evaluation))
    summary = build_summary(ri, rows, complete, predicted)
    if write_files:
        write_outputs(ri, summary)
    if as_json:
        print(tsum.dumps(summary))
    else:
        print_table(ri, summary, rows)
    if res.recording:
        log(f"recording written to {res.recording}")
    for f in res.failures:
        print(f"hybrid-testbed: {f}", file=sys.stderr)
    if child_failed:
        return ExitCode.RUNTIME
    if refused:  # the summary (printed) names the failed check
        return ExitCode.CHECKS_FAILED
    if not complete:  # no reduction from partial data: the table said how much is missing
        return ExitCode.SOLVER_OR_INCOMPLETE
    return ExitCode.RUNTIME if res.failures else ExitCode.OK
