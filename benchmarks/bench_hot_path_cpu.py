"""Benchmark: the composed control host's CPU time per DAQ frame on its hot path, this checkout next to another
commit (default ``main``) in the same run.

What it measures: the real nodes of ``hybrid-control-host --plant bridge`` (:func:`hybrid_testbed.control_host.
make_nodes`: ``testbed_bridge`` and ``active_controller`` linked in one process, configured and armed) on the lab
model (``lab-5story-si``, the README's design: ``--mode active --gamma1 5``), the channel map
``examples/lab_daq.yaml`` (24 channels: sensors, ground, the response), 1 kHz, the control PC's record on,
monitoring at 50 Hz.  The bridge's own reader thread is stopped; this process plays it: for each frame a sensor
datagram (``docs/daq_protocol.md``; smooth floor motion at 1.5 Hz, consistent positions, velocities and
accelerations, nothing saturates or trips a check) is sent over loopback UDP from the DAQ's address, then the reader
thread's work is done on this thread exactly as the reader does it once the socket is readable
(``TestbedBridgeNode._poll``: receive, sequence and decode, tare, the session and the record row, the CDR sample,
the controller's checks and law, the command back, the actuator datagram sent, the watchdog, the stale and end
checks, the monitoring and the real-time status requests) and its thread CPU time (``time.thread_time_ns``, user
+ system: robust to other load on the machine) is taken around it.  Frames are paced at the rate (absolute
deadlines), the first ``--warmup`` are not counted.  Printed per code: p50, p99, p99.9 and mean CPU per frame (us)
over ``--frames`` frames, and the wall time of the same call for reference.

Both codes get the same frames and the same design; the actuator datagrams' values and ``ref_seq`` and the record's
``raw``, ``values``, ``force``, ``command``, ``mode``, ``sample`` and ``seq`` of the two are compared (identical
is reported as such, else the largest difference).

The other code is the ``src`` tree of ``--baseline REF`` (``git archive``, into a temporary folder, put first on
``PYTHONPATH`` of its child process; the child prints which files it imported).  ``--baseline none``: this
checkout only.  Each code runs in its own child process, one after the other (``--repeats`` times, alternating:
on a shared machine the load of other processes changes from one run to the next and moves the CPU figures too,
by 10-20 %), with its own ``ROS_DOMAIN_ID`` (``tests/ros_harness.py``) and loopback discovery; the figures pooled
over the runs of each code are printed last.

Usage: ``source scripts/env.sh; .venv/bin/python benchmarks/bench_hot_path_cpu.py [--frames 20000]
[--warmup 2000] [--rate 1000] [--baseline main] [--repeats 3]``.  Prints figures; not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the shared ROS harness
from ros_harness import claim_domain, free_udp_ports, ros_env  # noqa: E402

MODEL = "lab-5story-si"
PACKAGES = ("hybrid_common", "hybrid_design", "structure_sim", "active_controller", "hybrid_testbed")
#: record fields compared between the two codes (the times differ by nature)
RECORD_FIELDS = ("sample", "seq", "raw", "values", "force", "command", "mode")


# -- the child: one code, the frames ------------------------------------------------------------------------------
def sensor_frames(cmap: Any, n: int, dt: float) -> list[list[float]]:
    """Raw sensor-frame values of ``n`` samples: floors moving at 1.5 Hz (mm-scale), the table at 0.3 m/s^2."""
    w = 2 * math.pi * 1.5
    out = []
    amp = 2e-3 * (1 + 0.2 * np.arange(5))
    ph = 0.1 * np.arange(5)
    for k in range(n):
        t = k * dt
        q = amp * np.sin(w * t + ph)
        qd = amp * w * np.cos(w * t + ph)
        ground = 0.3 * math.sin(2 * math.pi * 2.0 * t)
        abs_acc = -w * w * q + ground
        y = np.concatenate([q, qd[[0, 2, 4]]])
        out.append([float(v) for v in cmap.sensors_to_raw(y, ground, q, qd, abs_acc)])
    return out


def child(opts: argparse.Namespace) -> int:
    import rclpy
    from structure_sim.daq_codec import SENSOR_FRAME, decode, encode

    from hybrid_testbed import control_host

    rclpy.init(args=["--ros-args", "--params-file", opts.params])
    bridge_node, controller = control_host.make_nodes("bridge", "auto")
    b: Any = bridge_node
    b._closing.set()  # the reader thread stops: this thread reads instead
    b._waiter.join(timeout=5.0)
    assert not b._waiter.is_alive()
    daq = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    daq.bind(("127.0.0.1", opts.daq_port))
    daq.setblocking(False)
    b._keepalive()  # ready (no subscribers awaited): the run starts, one keep-alive frame goes out
    total = opts.warmup + opts.frames
    datagrams = [encode(SENSOR_FRAME, k, k * b.dt, vals, link=0x1234)
                 for k, vals in enumerate(sensor_frames(b.cmap, total, b.dt))]
    listen = ("127.0.0.1", opts.listen_port)
    while time.time() < opts.start_at:  # the other code's child set up too (side by side)
        time.sleep(0.01)
    cpu = np.zeros(total, np.int64)
    wall = np.zeros(total, np.int64)
    forces = np.full((total, b.cmap.n_actuator), np.nan)
    refs = np.full(total, -1, np.int64)
    prof = None
    if opts.profile:
        import cProfile

        prof = cProfile.Profile()
    t_next = time.monotonic()
    for k, data in enumerate(datagrams):
        t_next += b.dt
        pause = t_next - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        while True:  # the keep-alive and anything else sent before this frame
            try:
                daq.recv(4096)
            except BlockingIOError:
                break
        daq.sendto(data, listen)
        select.select([b.sock], [], [], 1.0)  # what the reader waits for before it polls
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        if prof is not None and k >= opts.warmup:
            prof.runcall(b._poll)
        else:
            b._poll()
        c1, w1 = time.thread_time_ns(), time.perf_counter_ns()
        cpu[k], wall[k] = c1 - c0, w1 - w0
        try:
            frame = decode(daq.recv(4096))
            forces[k], refs[k] = frame.values, frame.ref_seq
        except BlockingIOError:
            pass
    if prof is not None:
        prof.dump_stats(opts.profile)
    rec = b.session.record.arrays()
    counts = {"bridge_internal_errors": b.counts["internal_errors"], "controller_internal": controller.counts_internal,
              "controller_counts": {k: v for k, v in controller.core.counts.items() if v},
              # this branch's estimate from its timed samples; main's, measured on every sample
              "controller_own_cpu_us_per_frame": round(
                  getattr(controller, "cpu_own_s", controller._cpu_own_s) / total * 1e6, 1),
              "rows": int(b.session.record.rows), "answered": int(np.sum(refs >= 0))}
    np.savez(opts.out, cpu=cpu[opts.warmup:], wall=wall[opts.warmup:], forces=forces, refs=refs,
             **{f"rec_{f}": rec[f] for f in RECORD_FIELDS})
    import structure_sim.bridge as bridge_module
    print(json.dumps({"imported": bridge_module.__file__, **counts}), flush=True)
    b.close()
    return 0


# -- the parent: the design, the parameters, the codes side by side -----------------------------------------------
def write_params(tmp: Path, name: str, design: Path, rate: float, daq_port: int, listen_port: int) -> Path:
    bridge = {"design_file": str(design), "sample_rate": rate, "daq_host": "127.0.0.1", "daq_port": daq_port,
              "listen_host": "127.0.0.1", "listen_port": listen_port,
              "channel_map": str(ROOT / "examples/lab_daq.yaml"),
              "wait_for_subscribers": 0, "pretest": False, "record_file": str(tmp / f"{name}.record.npz"),
              "monitor_rate": 50.0, "keepalive_period": 60.0}
    # stale_timeout 10 s: a late wake-up of this (loaded) machine does not reset the controller's state, so both
    # codes answer the same samples from the same states and their outputs can be compared
    ctrl = {"design_file": str(design), "sample_rate": rate, "monitor_rate": 50.0, "stale_timeout": 10.0}
    text = "".join(f"/{node}:\n  ros__parameters:\n" + "".join(f"    {k}: {json.dumps(v)}\n" for k, v in p.items())
                   for node, p in (("testbed_bridge", bridge), ("active_controller", ctrl)))
    path = tmp / f"{name}.host.yaml"
    path.write_text(text)
    return path


def baseline_tree(ref: str, tmp: Path) -> Path:
    dest = tmp / "baseline"
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "src"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest / "src"


def start_child(name: str, src: Path | None, tmp: Path, design: Path, opts: argparse.Namespace, run: int,
                start_at: float, ports: list[int]) -> tuple[str, Path, subprocess.Popen, Any]:
    """A child for one code (its own domain, ``ports`` and parameters), its timed frames from ``start_at``
    (wall s)."""
    out = tmp / f"{name}_{run}.npz"
    daq_port, listen_port = ports
    params = write_params(tmp, f"{name}_{run}", design, opts.rate, daq_port, listen_port)
    domain = claim_domain()
    env = ros_env(tmp, domain.id)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src / p) for p in PACKAGES]
                                            + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    cmd = [sys.executable, __file__, "--child", "--params", str(params), "--out", str(out), "--frames",
           str(opts.frames), "--warmup", str(opts.warmup), "--daq-port", str(daq_port), "--listen-port",
           str(listen_port), "--start-at", repr(start_at)] + (
        ["--profile", opts.profile] if opts.profile and src is None else [])
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return name, out, proc, domain


def finish_child(name: str, out: Path, proc: subprocess.Popen, domain: Any, opts: argparse.Namespace
                 ) -> dict[str, Any]:
    try:
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        domain.release()
    if proc.returncode != 0:
        raise SystemExit(f"{name}: child failed ({proc.returncode}):\n{stdout[-3000:]}\n{stderr[-3000:]}")
    info = json.loads(stdout.strip().splitlines()[-1])
    data = dict(np.load(out))
    if opts.keep:
        Path(opts.keep).mkdir(parents=True, exist_ok=True)
        np.savez(Path(opts.keep) / out.name, **data)
    return {"name": name, "info": info, **data}


def stats(ns: np.ndarray) -> str:
    us = ns / 1e3
    return (f"p50 {np.percentile(us, 50):7.1f}  p99 {np.percentile(us, 99):7.1f}  p99.9 {np.percentile(us, 99.9):7.1f}"
            f"  mean {us.mean():7.1f}")


def compare(a: dict[str, Any], b: dict[str, Any]) -> str:
    lines = []
    for key in ("forces", "refs", *[f"rec_{f}" for f in RECORD_FIELDS]):
        x, y = a[key], b[key]
        if x.shape != y.shape:
            lines.append(f"{key}: shapes differ {x.shape} {y.shape}")
        elif np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            lines.append(f"{key}: identical")
        else:
            d = np.nanmax(np.abs(x.astype(float) - y.astype(float)))
            scale = np.nanmax(np.abs(x.astype(float)))
            lines.append(f"{key}: DIFFER, max |diff| {d:.3g} (max |value| {scale:.3g})")
    return "; ".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20000, help="frames counted (after the warm-up)")
    ap.add_argument("--warmup", type=int, default=2000, help="frames first, not counted")
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate (Hz): the pace of the frames")
    ap.add_argument("--baseline", default="main", help="the git ref to compare with, or 'none'")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs of each code, alternating (the machine's load changes between runs)")
    ap.add_argument("--one-at-a-time", dest="together", action="store_false",
                    help="run the two codes one after the other, not side by side")
    ap.add_argument("--keep", help="a folder to keep each run's arrays in (.npz)")
    ap.add_argument("--profile", help="cProfile the counted frames of this checkout into this file (the figures then "
                    "include the profiler's overhead)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--params", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--daq-port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--listen-port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--start-at", type=float, default=0.0, help=argparse.SUPPRESS)
    opts = ap.parse_args()
    if opts.child:
        return child(opts)
    with tempfile.TemporaryDirectory(prefix="bench_hot_path_cpu_") as tmp_s:
        tmp = Path(tmp_s)
        design = tmp / "design.yaml"
        subprocess.run([str(Path(sys.executable).parent / "hybrid-design"), "--model", MODEL, "--mode", "active",
                        "--gamma1", "5", "--out", str(design)], check=True, capture_output=True)
        codes: list[tuple[str, Path | None]] = [("this checkout", None)]
        if opts.baseline != "none":
            codes.insert(0, (f"baseline {opts.baseline}", baseline_tree(opts.baseline, tmp)))
        results: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in codes}
        for run in range(opts.repeats):
            if opts.together:  # side by side: the same load from the rest of the machine for both
                start_at = time.time() + 10.0  # both set up by then
                ports = free_udp_ports(2 * len(codes))
                started = [start_child(name.replace(" ", "_"), src, tmp, design, opts, run, start_at,
                                       ports[2 * i:2 * i + 2]) for i, (name, src) in enumerate(codes)]
                for (name, _), child_run in zip(codes, started):
                    results[name].append(finish_child(*child_run, opts))
            else:
                for name, src in codes:
                    child_run = start_child(name.replace(" ", "_"), src, tmp, design, opts, run, 0.0,
                                            free_udp_ports(2))
                    results[name].append(finish_child(*child_run, opts))
        print(f"hot path CPU per frame (us, time.thread_time_ns), {opts.frames} frames after {opts.warmup} warm-up, "
              f"{opts.rate:g} Hz, {MODEL}, examples/lab_daq.yaml, record on:")
        for name, runs in results.items():
            for r in runs:
                print(f"  {name:22s} cpu  {stats(r['cpu'])}   (wall {stats(r['wall'])})")
                print(f"  {'':22s} {json.dumps(r['info'])}")
        if opts.repeats > 1:
            print(f"pooled over the {opts.repeats} runs of each code ({opts.repeats * opts.frames} frames):")
            for name, runs in results.items():
                print(f"  {name:22s} cpu  {stats(np.concatenate([r['cpu'] for r in runs]))}   median of the runs' "
                      f"p50 {np.median([np.percentile(r['cpu'], 50) for r in runs]) / 1e3:.1f}")
        if len(codes) == 2:
            base, new = results[codes[0][0]][0], results[codes[1][0]][0]
            print("outputs, baseline vs this checkout: " + compare(base, new))
    return 0


if __name__ == "__main__":
    sys.exit(main())
