"""Command line of ``hybrid-testbed`` (the console script's entry is :func:`hybrid_testbed.launcher.main`)."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from hybrid_common.dds_profile import RANGE_ENV, configure_process, open_range_warning
from hybrid_common.design_io import load_design
from hybrid_common.errors import ExitCode, exit_interrupted, interrupt_on_terminate
from hybrid_common.evaluation_model import load_evaluation_model, resolve_building
from hybrid_common.model import ModelError
from structure_sim.ground_motion import EXCITATIONS, make_ground_motion

from .children import ChildFailed, child_env
from .report import MeasuredGroundMotion, ReportInput, report
from .run import run_testbed
from .testbed_config import (
    ARM_MODES,
    DEFAULT_CONFIG,
    DISCOVERY_RANGES,
    PASSIVE_MODES,
    PLANT_ENV,
    PLANTS,
    ConfigError,
    TestbedConfig,
    apply_overrides,
    builtin_configs,
    load_config,
)

DESCRIPTION = ("``hybrid-testbed``: run an earthquake on the ROS 2 node suite and compare uncontrolled / passive / "
               "hybrid.")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hybrid-testbed", description=DESCRIPTION,
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("config", nargs="?", default=None, help=f"built-in config name or YAML path (keys: "
                    f"docs/config.md; default {DEFAULT_CONFIG}; built-in: lu-skelton-5story, lab-5story-si)")
    ap.add_argument("--config", dest="config_opt", default=None, help="same as the positional config")
    ap.add_argument("--design", help="design file (overrides the config's design)")
    ap.add_argument("--model", help="model name or path (overrides the config's)")
    ap.add_argument("--mode", choices=("active", "passive", "hybrid"), help="compute a design in this mode")
    ap.add_argument("--gamma1", type=float, help="H-infinity limit for a computed design")
    ap.add_argument("--ground-motion", help="record name or kanai_tajimi / sine / none")
    ap.add_argument("--excitation", choices=EXCITATIONS,
                    help="an identification run: this ground excitation on the bare building (p = 0) with the zero "
                    "controller; the plant record (--out) is the input of hybrid-identify")
    ap.add_argument("--band", type=float, nargs=2, metavar=("LOW", "HIGH"),
                    help="frequency band of --excitation (Hz; default 0.5 20)")
    ap.add_argument("--rms", type=float, help="RMS ground acceleration of --excitation (model units; default 0.5)")
    ap.add_argument("--pga", type=float, help="peak ground acceleration in model units (m/s^2 for SI)")
    ap.add_argument("--pga-g", type=float, help="peak ground acceleration in g (SI models)")
    ap.add_argument("--time-scale", type=float, help="multiplies the record's time axis")
    ap.add_argument("--duration", type=float, help="simulated seconds (0 = whole record)")
    ap.add_argument("--sample-rate", type=float, help="sensor/controller rate (Hz)")
    ap.add_argument("--no-lockstep", action="store_true", help="free-running plant (wall clock or real_time_factor)")
    ap.add_argument("--real-time-factor", type=float, help="free-running sim-clock speed (with --no-lockstep)")
    ap.add_argument("--realtime-priority", type=int, metavar="N",
                    help="SCHED_FIFO priority 1-99 for the plant and controller threads where the OS permits "
                         "(reported in run.cpu_affinity, never required); 0 = off; default 50 free-running, "
                         "off in lock-step")
    ap.add_argument("--monitor-rate", type=float, metavar="HZ",
                    help="rate of the monitoring topics (response, ground acceleration, floor forces, tensions); "
                         "0 = every sample; default every sample in lock-step, 50 Hz free-running")
    ap.add_argument("--discovery-range", default="LOCALHOST", type=str.upper, choices=DISCOVERY_RANGES,
                    help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes; LOCALHOST and OFF use the suite's Fast DDS "
                    "profile (loopback and shared memory only); SUBNET (a real multi-host testbed) opens DDS to "
                    "the network, with a warning")
    ap.add_argument("--plant", choices=PLANTS, default=None,
                    help=f"plant: structure-sim, fake-daq behind testbed-bridge, or daq: the bridge against a DAQ the "
                    f"launcher does not start (--daq-host ...) (default: ${PLANT_ENV}, else the config's plant, else "
                    f"sim)")
    daq = ap.add_argument_group("DAQ mode (--plant daq: a DAQ the launcher does not start, docs/daq_protocol.md)")
    daq.add_argument("--daq-host", metavar="H", help="address of the DAQ (actuator frames go there; default the "
                     "config's daq_host, 127.0.0.1)")
    daq.add_argument("--daq-port", type=int, metavar="P", help="UDP port the DAQ listens on for actuator frames")
    daq.add_argument("--listen-host", metavar="L", help="address this PC receives sensor frames on (127.0.0.1)")
    daq.add_argument("--listen-port", type=int, metavar="Q", help="UDP port this PC receives sensor frames on")
    daq.add_argument("--channel-map", metavar="FILE", help="the DAQ's channel map (YAML, docs/daq_protocol.md); "
                     "default the model's default map")
    daq.add_argument("--allow-remote", action=argparse.BooleanOptionalAction, default=None,
                     help="allow non-loopback DAQ / listen addresses (a DAQ on the network)")
    daq.add_argument("--daq-end-gap", type=float, metavar="S", help="the run ends when the DAQ is silent this long "
                     "(s; default 0.5; also --plant bridge, after the fake DAQ's record); --duration also ends it "
                     "(its run phase, s; 0 = until the DAQ stops)")
    daq.add_argument("--daq-key-file", metavar="FILE", help="the DAQ link's shared key (16-1024 bytes; "
                     "docs/daq_protocol.md): every datagram authenticated with HMAC-SHA256 (also --plant bridge)")
    daq.add_argument("--check-s", type=float, metavar="S", help="length of the pre-test check phase at rest (s, 1)")
    daq.add_argument("--tare-s", type=float, metavar="S", help="length of the tare at rest (s, 1)")
    ap.add_argument("--namespace", metavar="NS", help="run every node of the testbed in ROS namespace NS "
                    "(--ros-args -r __ns:=/NS; /clock remapped to /NS/clock): testbeds side by side in one domain")
    ap.add_argument("--cpu-affinity", action=argparse.BooleanOptionalAction, default=None,
                    help="pin the plant to one core and the controller to another (default: on where there are at "
                    "least 2 cores; reported as run.cpu_affinity)")
    ap.add_argument("--composition", action=argparse.BooleanOptionalAction, default=None,
                    help="run the plant interface (bridge or sim) and the controller in one process, the hot path an "
                    "in-process call (hybrid-control-host; default: on free-running, off in lock-step)")
    ap.add_argument("--arm", choices=ARM_MODES, default=None,
                    help="auto: arm the plant and the controller before the first sample once configured; manual: "
                    "run in shadow (zero force) until the operator arms (Enter on a TTY, or ros2 service call "
                    "/<ns>/hybrid_testbed_recorder/arm std_srvs/srv/Trigger); default: the config's arm, auto")
    ap.add_argument("--passive", choices=PASSIVE_MODES, default=None,
                    help="installed: the design's passive devices are in the building (the report lists them); "
                    "emulated: the building is bare and the actuators add their forces from the measured signals; "
                    "default: the config's passive, installed")
    ap.add_argument("--evaluation-model", metavar="FILE|NAME",
                    help="the plant runs this evaluation model (built-in name or file, docs/evaluation_model.md) "
                         "instead of the design model, whichever plant runs; the controller validates K against its "
                         "actuators and delay")
    ap.add_argument("--record", metavar="FILE.mcap", help="record the run's contract topics to MCAP (hybrid-record)")
    ap.add_argument("--live", metavar="[HOST:]PORT",
                    help="watch the run live: start hybrid-live, a Foxglove-protocol feed on HOST:PORT (127.0.0.1 "
                         "unless given; Foxglove's default port is 8765) and its page on PORT + 1 (docs/live.md)")
    ap.add_argument("--live-page", type=int, metavar="PORT", help="port of the live page (default: --live's PORT + 1)")
    ap.add_argument("--design-node", choices=("auto", "on", "off"), default="auto",
                    help="start hybrid-design-node (auto: when installed)")
    ap.add_argument("--out", type=Path, help="directory for the recorded run (CSV, NPZ), summary.json and logs")
    ap.add_argument("--json", action="store_true", help="print one machine-readable summary to stdout")
    ap.add_argument("--no-cache", action="store_true", help="recompute the design even if cached")
    ap.add_argument("--list-configs", action="store_true", help="list the built-in configs and exit")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return ap




def _logger(quiet: bool) -> Callable[[str], None]:
    def log(msg: str) -> None:
        if not quiet:
            print(f"hybrid-testbed: {msg}", file=sys.stderr, flush=True)
    return log


def _ground_motion(cfg: TestbedConfig):  # noqa: ANN202 - (GroundMotion, sampled a_g)
    try:
        return make_ground_motion(str(cfg.ground_motion.get("kind", "el_centro")), **cfg.ground_kwargs())
    except ValueError as exc:  # GroundMotionError: names the field
        raise ConfigError(str(exc)) from None


def _workdir(out: Path | None) -> tuple[Path, str | None]:
    """The run's directory: ``--out``, else a temporary one (returned too, to be removed)."""
    if out:
        workdir = out.resolve()
        workdir.mkdir(parents=True, exist_ok=True)
        return workdir, None
    tmp = tempfile.mkdtemp(prefix="hybrid-testbed-")
    return Path(tmp), tmp


def _prepare_and_run(args: argparse.Namespace, log: Callable[[str], None]) -> tuple[ReportInput, str | None]:
    """Config, ground motion, design, the run; (what the report needs, the temporary directory or None)."""
    from .testbed_design import ensure_design  # the engine (cvxpy, ~2 s) only when a run starts

    cfg = apply_overrides(load_config(args.config_opt or args.config or DEFAULT_CONFIG), args)
    if (warning := open_range_warning(args.discovery_range)) is not None:
        print(f"hybrid-testbed: {warning}", file=sys.stderr, flush=True)
    os.environ[RANGE_ENV] = args.discovery_range
    configure_process(os.environ)  # the launcher's own node too (the children: child_env)
    gm, ag = _ground_motion(cfg)
    workdir, tmp = _workdir(args.out)
    try:
        design_path = ensure_design(cfg, workdir, use_cache=not args.no_cache, log=log)
        design = load_design(design_path)
        if cfg.evaluation_model:  # one for another design model is refused here, not by a plant at start-up
            try:
                resolve_building(load_evaluation_model(cfg.evaluation_model), design.model)
            except ModelError as exc:
                raise ConfigError(f"evaluation_model: {exc}") from None
        if args.out and design_path.parent != workdir:
            shutil.copyfile(design_path, workdir / "design.yaml")
        log(f"config {cfg.source}: model {design.model.name}, design {design.design_id} "
            f"({design.data.get('mode')}, gamma1 {design.gamma1:g}), ground motion {gm.name} PGA {gm.pga:.4g}, "
            f"{ag.size} samples at {cfg.sample_rate:g} Hz, {'lock-step' if cfg.lockstep else 'free-running'}, "
            f"plant {cfg.plant}")
        res = run_testbed(cfg, design_path, design, int(ag.size), child_env(args.discovery_range), workdir, log,
                          args.design_node, progress=not args.quiet, design_pga=float(gm.pga))
        if cfg.plant == "daq":  # the ground motion is the one the DAQ measured (run phase of the bridge's record)
            ag = res.recorded.ground_accel if res.recorded is not None else np.zeros(0)
            gm = MeasuredGroundMotion("measured by the DAQ", float(np.max(np.abs(ag))) if ag.size else 0.0)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportInput(cfg, design, design_path, gm, ag, res, workdir), tmp


def keep_stdout_for_results() -> None:
    """From now on the process's standard output carries only what Python prints (the table, the ``--json``
    summary): ``sys.stdout`` writes to a copy of file descriptor 1, and descriptor 1 itself goes to stderr, so what a
    library writes there at the C level (Fast DDS logs its errors to stdout) cannot break a ``--json`` reader."""
    sys.stdout.flush()
    results = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = open(results, "w", buffering=1, encoding=sys.stdout.encoding,  # noqa: SIM115 - the process's
                      errors=sys.stdout.errors, closefd=True)


def main(argv: list[str] | None = None) -> int:
    """``hybrid-testbed``; returns the exit code (:class:`hybrid_common.errors.ExitCode`)."""
    args = build_parser().parse_args(argv)
    if args.list_configs:
        print("\n".join(builtin_configs()))
        return ExitCode.OK
    keep_stdout_for_results()  # before rclpy starts in this process
    # SIGTERM / SIGHUP leave like Ctrl-C: clean up, exit 128 + signal (ExitCode.SIGINT / SIGTERM)
    with interrupt_on_terminate():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """The run of :func:`main`: prepare, run, report; every failure and interruption as its exit code."""
    log = _logger(args.quiet)
    try:
        ri, tmp = _prepare_and_run(args, log)
    except KeyboardInterrupt as exc:
        return exit_interrupted(exc, log)
    except (ConfigError, ModelError) as exc:
        print(f"hybrid-testbed: invalid input: {exc}", file=sys.stderr)
        return ExitCode.INVALID_INPUT
    except ChildFailed as exc:
        print(f"hybrid-testbed: {exc}", file=sys.stderr)
        return ExitCode.SOLVER_OR_INCOMPLETE
    except Exception as exc:  # noqa: BLE001 - design engine errors etc.
        from hybrid_design.results import InfeasibleGammaError  # loaded by then if a design was computed

        print(f"hybrid-testbed: {exc}", file=sys.stderr)
        return ExitCode.INFEASIBLE if isinstance(exc, InfeasibleGammaError) else ExitCode.SOLVER_OR_INCOMPLETE
    try:
        return report(ri, args.json, bool(args.out), log)
    except KeyboardInterrupt as exc:
        return exit_interrupted(exc, log)
    finally:
        if tmp is not None and not ri.result.failures:
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp is not None:
            log(f"logs kept in {tmp}/logs")
