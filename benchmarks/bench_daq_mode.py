"""Benchmark: a DAQ-mode run (``hybrid-testbed --plant daq``) at 1 kHz on lab-5story-si against a fake DAQ the
launcher did not start, next to this machine's own wake-up floor measured in the same run.

1. The floor: ``benchmarks/bench_wake_jitter.py``'s bare loops with the testbed's real-time settings (one per
   hot-path core, ``SCHED_FIFO`` 50, pinned, 0 us wake-up latency), for ``--floor-seconds``.
2. The run: ``fake-daq`` started here (at ``SCHED_FIFO`` 50 where permitted, on the first core: it stands in for a
   DAQ's hardware clock) with the lab model, ``--pre-roll`` covering the checks and the tare, ``--seconds`` of El
   Centro; then
   ``hybrid-testbed lab-5story-si --plant daq`` at its address, ``--json``.  Printed: the checks, the on-time
   fraction, host-late and DAQ-late counts (``run.realtime``, from the bridge's own record), the controller's
   latency, and the floor's share of wake-ups later than a period -- what the machine alone explains.
3. The machine's floor *during* the run: a bare loop like the floor's (:func:`probe`) on each core for the whole
   run, one ``SCHED_FIFO`` step above everything the testbed runs (it preempts the hot path for a few
   microseconds a period), recording when each of its wake-ups was due and when it came.  Where it woke late the
   core was not available even to the highest-priority thread: the machine's own stall (the VM's virtual CPU not
   running, the kernel busy).  A host-late sample of the bridge's record (its answer left more than a period after
   its frame arrived) is *explained by the machine* when, without the stall time between its frame's arrival and
   its answer (:func:`stalled`), it would have been in time; the rest are the host's.  The floor measured before
   the run says how often the machine stalls; this says which late samples it caused.

Usage: ``.venv/bin/python benchmarks/bench_daq_mode.py [--rate 1000] [--seconds 60] [--floor-seconds 20]``.
Prints figures; not a test.  Machine load from other processes shows up in the numbers.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

import bench_wake_jitter  # noqa: E402
from ros_harness import BIN, claim_domain, free_udp_ports, ros_env  # noqa: E402


def floor(rate: float, seconds: float) -> list[tuple[int, float, int, int]]:
    """Per core: (core, p99 lateness us, wake-ups later than a period, wake-ups) with the real-time settings."""
    out = []
    for core, late, _notes in bench_wake_jitter.run(True, rate, seconds, sorted(os.sched_getaffinity(0))[:2]):
        out.append((core, float(np.percentile(late, 99)), int((late > 1e6 / rate).sum()), int(late.size)))
    return out


#: SCHED_FIFO priority of the run-time probe: above the testbed's (``--realtime-priority`` 50, its hot path 51)
PROBE_PRIORITY = 60
#: Longest run the probe records (s)
PROBE_MAX_S = 900.0


def probe(core: int, rate: float, stop: mp.Event, path: str) -> None:  # type: ignore[valid-type]
    """A bare loop on ``core`` at :data:`PROBE_PRIORITY`: sleep to the next period boundary, note when it woke, until
    ``stop``; saves ``due`` and ``woke`` (monotonic s) to ``path`` (``.npy`` of shape (2, n))."""
    notes = []
    try:
        os.sched_setaffinity(0, [core])
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PROBE_PRIORITY))
    except (OSError, AttributeError) as exc:
        notes.append(str(exc))
    period = 1.0 / rate
    out = np.zeros((2, int(PROBE_MAX_S * rate)))
    t0 = time.monotonic() + 0.05
    k = 0
    while k < out.shape[1] and not stop.is_set():
        due = t0 + (k + 1) * period
        left = due - time.monotonic()
        if left > 0:
            time.sleep(left)
        out[0, k], out[1, k] = due, time.monotonic()
        k += 1
    np.save(path, out[:, :k])
    if notes:
        Path(path + ".notes").write_text("; ".join(notes))


def stalled(due: np.ndarray, woke: np.ndarray, t_from: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """Per interval ``[t_from, t_to]``: the time (s) within it that the probe's core was stalled, the union of the
    probe's waits ``[due, woke]`` past their due time (merged where a wait ran into the next period)."""
    late = woke > due
    lo, hi = due[late], woke[late]
    if lo.size == 0:
        return np.zeros_like(t_from)
    order = np.argsort(lo)
    lo, hi = lo[order], np.maximum.accumulate(hi[order])
    start = np.r_[True, lo[1:] > hi[:-1]]  # merged intervals: a new one where the previous ended before it
    group = np.cumsum(start) - 1
    m_lo = lo[start]
    m_hi = np.zeros(m_lo.size)
    np.maximum.at(m_hi, group, hi)
    cum = np.r_[0.0, np.cumsum(m_hi - m_lo)]

    def before(t: np.ndarray) -> np.ndarray:  # stall time before t
        i = np.searchsorted(m_lo, t, side="right")  # intervals starting at or before t
        full = cum[np.maximum(i - 1, 0)]
        part = np.where(i > 0, np.clip(t - m_lo[np.maximum(i - 1, 0)], 0.0,
                                       (m_hi - m_lo)[np.maximum(i - 1, 0)]), 0.0)
        return np.where(i > 0, full + part, 0.0)

    return before(np.asarray(t_to, float)) - before(np.asarray(t_from, float))


def attribute(record: Path, probe_file: Path, rate: float) -> dict[str, int]:
    """Host-late run samples of the bridge's ``record`` and how many of them the probe's stalls explain."""
    from structure_sim.pretest import RUN_MODES

    rec, (due, woke) = np.load(record), np.load(probe_file)
    run = np.isin(rec["mode"], RUN_MODES)
    t_arr, t_sent = rec["t_arrival"][run], rec["t_sent"][run]
    dt = 1.0 / rate
    late = np.isfinite(t_sent) & (t_sent - t_arr > dt)
    stall = stalled(due, woke, t_arr[late], t_sent[late])
    explained = (t_sent[late] - t_arr[late]) - stall <= dt
    covered = (due.size > 0) and bool(due[0] <= t_arr[0] and woke[-1] >= np.nanmax(t_sent))
    return {"samples": int(run.sum()), "host_late": int(late.sum()), "explained": int(explained.sum()),
            "probe_wakeups": int(due.size), "probe_late": int(((woke - due) > dt).sum()),
            "probe_covers_run": int(covered)}


def daq_model(tmp: Path) -> Path:
    """The fake DAQ's building: lab-5story-si with 10 um / 10 um/s sensor noise (a noise-free channel is constant
    at rest, and the check ``alive`` refuses it)."""
    text = (HERE.parent / "src/hybrid_common/hybrid_common/data/models/lab-5story-si.yaml").read_text()
    path = tmp / "lab_noisy.yaml"
    path.write_text(text.replace("  noise: 0.0", "  noise: 1.0e-5"))
    return path


def _on_plant_core() -> None:
    """The fake DAQ on the first core, where the launcher puts a plant (it stands in for a DAQ computer of its own:
    unpinned, a real-time DAQ process could land on the control host's core)."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def daq_run(rate: float, seconds: float, tmp: Path) -> dict:
    """The fake DAQ, then the launcher in DAQ mode; the launcher's ``--json`` summary."""
    daq_port, bridge_port = free_udp_ports(2)
    with claim_domain() as domain:
        env = ros_env(tmp, domain, HYBRID_TESTBED_CACHE=str(tmp / "cache"))
        chrt = ["chrt", "-f", "50"] if shutil.which("chrt") and subprocess.run(
            ["chrt", "-f", "50", "true"], capture_output=True).returncode == 0 else []
        daq = subprocess.Popen([*chrt, str(BIN / "fake-daq"), "--model", str(daq_model(tmp)),
                                "--sample-rate", repr(rate), "--ground-motion", "el_centro", "--pga-g", "0.15",
                                "--duration", repr(seconds),
                                "--pre-roll", "3", "--port", str(daq_port), "--bridge-port", str(bridge_port),
                                "--offsets", "floor_1.position=0.002", "--exit-on-end",
                                "--record-file", str(tmp / "fake.record.npz")],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                               preexec_fn=_on_plant_core)
        stop = mp.Event()
        probe_core = sorted(os.sched_getaffinity(0))[-1]  # the control host's core (the launcher's controller core)
        prober = mp.Process(target=probe, args=(probe_core, rate, stop, str(tmp / "probe.npy")))
        prober.start()
        try:
            r = subprocess.run([str(BIN / "hybrid-testbed"), "lab-5story-si", "--plant", "daq", "--mode", "active",
                                "--gamma1", "5", "--sample-rate", repr(rate), "--daq-port", str(daq_port),
                                "--listen-port", str(bridge_port), "--duration", "0", "--json", "--quiet",
                                "--out", str(tmp / "out")],
                               env=env, capture_output=True, text=True, timeout=240 + 3 * seconds)
        finally:
            daq.wait(timeout=60)
            stop.set()
            prober.join(timeout=30)
    if not r.stdout.strip():
        raise SystemExit(f"hybrid-testbed exit {r.returncode}: {r.stderr[-2000:]}")
    summary = json.loads(r.stdout)
    records = sorted((tmp / "out").rglob("*.record.npz"))
    attributed = (attribute(records[0], tmp / "probe.npy", rate)
                  if records and (tmp / "probe.npy").exists() else None)
    notes = (tmp / "probe.npy.notes").read_text() if (tmp / "probe.npy.notes").exists() else ""
    return {"exit": r.returncode, **summary, "probe": {"core": probe_core, "attributed": attributed,
                                                       "notes": notes}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate (Hz)")
    ap.add_argument("--seconds", type=float, default=60.0, help="ground motion after the pre-roll (s)")
    ap.add_argument("--floor-seconds", type=float, default=20.0, help="duration of the wake-up floor run (s)")
    args = ap.parse_args()
    fl = floor(args.rate, args.floor_seconds)
    with tempfile.TemporaryDirectory(prefix="bench-daq-mode-") as tmp:
        s = daq_run(args.rate, args.seconds, Path(tmp))
    rt = s["run"]["realtime"]
    n = rt["samples"] or 0
    lat = rt.get("controller_latency_us") or {}
    print(f"DAQ mode, lab-5story-si, {args.rate:g} Hz, {args.seconds:g} s of El Centro after a 3 s pre-roll: exit "
          f"{s['exit']}; checks {', '.join(c['name'] + (' ok' if c['ok'] else ' FAILED') for c in s['checks'])}")
    print(f"  run phase {n} samples: on time {rt['commands_on_time']} ({100 * rt['on_time_fraction']:.3f} %), late "
          f"{rt['commands_late']}, missing {rt['commands_missing']}; host-late {rt['host_late']} "
          f"({100 * rt['host_late'] / max(n, 1):.3f} %), DAQ-late {rt['daq_late']} "
          f"({100 * rt['daq_late'] / max(n, 1):.3f} %); controller p50/p99/max {lat.get('p50') or 0:.0f}/"
          f"{lat.get('p99') or 0:.0f}/{lat.get('max') or 0:.0f} us")
    for core, p99, missed, total in fl:
        print(f"  floor (bench_wake_jitter, FIFO 50 + pin + 0 us, {args.floor_seconds:g} s) core {core}: p99 "
              f"{p99:.0f} us, {missed} of {total} wake-ups later than a period ({100 * missed / total:.3f} %)")
    worst = max(100 * m / t for _c, _p, m, t in fl)
    print(f"  host-late beyond the floor: {100 * rt['host_late'] / max(n, 1) - worst:+.3f} % of samples "
          f"(target <= 0.1 %)")
    pr, a = s["probe"], s["probe"]["attributed"]
    if a is None:
        print("  run-time probe: no record or no probe data")
    else:
        host = a["host_late"] - a["explained"]
        print(f"  run-time probe (core {pr['core']}, FIFO {PROBE_PRIORITY}, {a['probe_wakeups']} wake-ups, "
              f"{a['probe_late']} later than a period, covers the run: {bool(a['probe_covers_run'])}"
              + (f"; {pr['notes']}" if pr["notes"] else "") + f"): of {a['host_late']} host-late samples (the "
              f"record's {a['samples']} run samples) {a['explained']} explained by the machine's own stalls, "
              f"{host} not: {100 * host / max(a['samples'], 1):.3f} % of samples (target <= 0.1 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
