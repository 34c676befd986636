"""Benchmark (issue 19 targets): what watching a run live costs the hot path.

Runs ``hybrid-testbed lab-5story-si --no-lockstep --sample-rate R --duration D --json`` alternately without and
with ``--live 127.0.0.1:PORT`` and one client connected for the whole run (``--client browser``: the built-in
page in headless Chromium, as an operator watches; ``--client ws``: a Foxglove-protocol WebSocket client reading
every channel), ``--runs`` times each, and prints side by side, per run: the on-time fraction counted at the
plant, the controller's own p99 latency, and with the feed the CPU share of a core of the ``hybrid-live``
process over the run (utime + stime from ``/proc``, sampled every 0.5 s from the launcher's "running" line to
the process's end), split by thread group (the Python threads, the middleware's, the SDK's server: per thread
from ``/proc/PID/task``) and, with the page, that of the browser (every process of its tree).  Then the spread
(min..max) of the runs without the feed against the runs with it, and the load average at the start and the end
(other processes of the machine show up in the figures).

Targets: with the feed, the on-time fraction and the controller p99 within the run-to-run spread of the runs
without it; the feed under 5 % of a core.

Usage: ``.venv/bin/python benchmarks/bench_live.py [--rate 1000] [--duration 20] [--runs 3] [--client browser]``.
Prints figures; not a test.  Machine load from other processes shows up in the numbers.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
from ros_harness import BIN, claim_domain, ros_env  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu_s(pid: int) -> float | None:
    """utime + stime of ``pid`` (s), None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


#: The ``hybrid-live`` thread groups of the per-thread CPU figures, by thread name: the middleware's (Fast DDS
#: names its threads ``dds.*``), the SDK's WebSocket server (``tokio-*``), the rest (the Python threads: the main
#: thread with the executor, the drain thread, the page's HTTP server).
THREAD_GROUPS = (("dds", "dds."), ("sdk", "tokio"), ("python", ""))


def _thread_cpu_s(pid: int) -> dict[int, tuple[str, float]]:
    """Per live thread of ``pid``: its :data:`THREAD_GROUPS` group and utime + stime (s)."""
    out: dict[int, tuple[str, float]] = {}
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        group = next(g for g, prefix in THREAD_GROUPS if name.startswith(prefix))
        out[int(task.name)] = (group, (int(fields[11]) + int(fields[12])) / CLK_TCK)
    return out


def _group_shares(samples: list[tuple[float, dict[int, tuple[str, float]]]]) -> dict[str, float] | None:
    """CPU share of a core per thread group between the first and the last sample: per thread, its last value
    seen less its first (a thread that ends keeps what it used until its last sample)."""
    if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
        return None
    first: dict[int, tuple[str, float]] = {}
    last: dict[int, float] = {}
    for _, threads in samples:
        for tid, (group, c) in threads.items():
            first.setdefault(tid, (group, c))
            last[tid] = c
    out = dict.fromkeys((g for g, _ in THREAD_GROUPS), 0.0)
    for tid, (group, c0) in first.items():
        out[group] += last[tid] - c0
    span = samples[-1][0] - samples[0][0]
    return {g: v / span for g, v in out.items()}


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                kids = [int(c) for c in (task / "children").read_text().split()]
                out += kids
                todo += kids
        except OSError:
            continue
    return out


def _live_pid(launcher: int) -> int | None:
    for p in _descendants(launcher):
        try:
            argv = Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(a.endswith(b"hybrid-live") for a in argv[:4]):
            return p
    return None


class _WsClient:
    """A Foxglove-protocol client reading every channel on its own thread."""

    def __init__(self, port: int) -> None:
        self.port, self.count, self.stop = port, 0, threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _run(self) -> None:
        import websockets

        end = time.monotonic() + 60
        while not self.stop.is_set():
            try:
                async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"],
                                              max_size=None) as ws:
                    while not self.stop.is_set():
                        msg = await ws.recv()
                        if isinstance(msg, str):
                            m = json.loads(msg)
                            if m.get("op") == "advertise":
                                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                    {"id": i, "channelId": c["id"]} for i, c in enumerate(m["channels"], 1)]}))
                        else:
                            self.count += 1
            except (OSError, websockets.ConnectionClosed):
                if time.monotonic() > end:
                    return
                await asyncio.sleep(0.1)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


def run(rate: float, duration: float, live: bool, client: str, tmp: Path, domain: int, i: int) -> dict[str, Any]:
    out = tmp / f"{'live' if live else 'plain'}_{i}"
    port = _free_port()
    cmd = [str(BIN / "hybrid-testbed"), "lab-5story-si", "--no-lockstep", "--sample-rate", f"{rate:g}",
           "--duration", f"{duration:g}", "--json", "--out", str(out)]
    if live:
        cmd += ["--live", f"127.0.0.1:{port}", "--live-page", str(_free_port())]
    proc = subprocess.Popen(cmd, env=ros_env(tmp, domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    err: list[str] = []
    running, page = threading.Event(), [""]

    def read_err() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            err.append(line)
            m = re.search(r"live feed \S+ \(\S+\), page (\S+) ", line)
            if m:
                page[0] = m.group(1)
            if re.search(r"running \d+ samples", line):
                running.set()

    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()
    browser, ws, cpu, client_cpu = None, None, [], []
    threads: list[tuple[float, dict[int, tuple[str, float]]]] = []
    try:
        if live:
            end = time.monotonic() + 120
            while not page[0] and proc.poll() is None and time.monotonic() < end:
                time.sleep(0.05)
            if client == "browser":
                from headless_browser import Browser

                browser = Browser(out)
                browser.open(page[0])
            else:
                ws = _WsClient(port)
            running.wait(120)
            pid = _live_pid(proc.pid)
            while pid is not None and proc.poll() is None:
                c = _cpu_s(pid)
                if c is None:
                    break
                cpu.append((time.monotonic(), c))
                threads.append((time.monotonic(), _thread_cpu_s(pid)))
                if browser is not None:  # the browser's whole process tree (renderer, GPU process, ...)
                    tree = [browser.proc.pid, *_descendants(browser.proc.pid)]
                    client_cpu.append((time.monotonic(), sum(_cpu_s(p) or 0.0 for p in tree)))
                time.sleep(0.5)
        stdout, _ = proc.communicate(timeout=120 + 5 * duration)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        count = browser.evaluate("window.hybridLive.count") if browser is not None else ws.count if ws else None
        if browser is not None:
            browser.close()
        if ws is not None:
            ws.close()
        reader.join(timeout=5)
    try:
        summary = json.loads(stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"exit": proc.returncode, "error": "".join(err[-3:])}
    rt = summary.get("run", {}).get("realtime") or {}
    def share_of(samples: list[tuple[float, float]]) -> float | None:
        return (samples[-1][1] - samples[0][1]) / (samples[-1][0] - samples[0][0]) if len(samples) >= 2 else None

    share = share_of(cpu)
    return {"threads": _group_shares(threads),
            "exit": proc.returncode, "on_time": rt.get("on_time_fraction"),
            "p99": (rt.get("controller_latency_us") or {}).get("p99"), "feed_cpu": share, "received": count,
            "client_cpu": share_of(client_cpu),
            "complete": summary.get("run", {}).get("complete")}


def _f(v: object, fmt: str) -> str:
    return "?" if v is None else format(v, fmt)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate (Hz)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of El Centro")
    ap.add_argument("--runs", type=int, default=3, help="runs each, without and with the feed")
    ap.add_argument("--client", choices=("browser", "ws"), default="browser",
                    help="the connected client: the page in headless Chromium, or a WebSocket client")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-live-"))
    claim = claim_domain()
    print(f"lab-5story-si, free-running {args.rate:g} Hz, {args.duration:g} s of El Centro, client {args.client}; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'run':>3s} {'feed':>5s} {'exit':>4s} {'complete':>8s} {'on time':>9s} {'ctrl p99 us':>11s} "
          f"{'feed CPU':>8s} {'client got':>10s} {'page CPU':>8s}  feed CPU per thread group (python / dds / sdk)")
    res: dict[bool, list[dict[str, Any]]] = {False: [], True: []}
    for i in range(args.runs):
        for live in (False, True):
            r = run(args.rate, args.duration, live, args.client, tmp, claim.id, i)
            res[live].append(r)
            if "error" in r:
                print(f"{i + 1:3d} {'on' if live else 'off':>5s} {r['exit']:4d} failed: {r['error']}", flush=True)
                continue
            print(f"{i + 1:3d} {'on' if live else 'off':>5s} {r['exit']:4d} {str(r['complete']):>8s} "
                  f"{_f(None if r['on_time'] is None else 100 * r['on_time'], '8.3f')}% {_f(r['p99'], '11.0f')} "
                  f"{_f(None if r['feed_cpu'] is None else 100 * r['feed_cpu'], '7.2f')}% "
                  f"{_f(r['received'], '10d')} "
                  f"{_f(None if r.get('client_cpu') is None else 100 * r['client_cpu'], '7.2f')}%  "
                  + (" / ".join(f"{100 * r['threads'][g]:.2f}" for g, _ in THREAD_GROUPS) + " %"
                     if r.get("threads") else ""), flush=True)

    def spread(live: bool, key: str) -> tuple[float, float] | None:
        v = [r[key] for r in res[live] if r.get(key) is not None]
        return (min(v), max(v)) if v else None

    for key, scale, unit in (("on_time", 100.0, "%"), ("p99", 1.0, " us")):
        off, on = spread(False, key), spread(True, key)
        if off is None or on is None:
            print(f"{key}: no figures")
            continue
        # within the spread or better: no run with the feed worse than the worst run without it
        ok = on[0] >= off[0] if key == "on_time" else on[1] <= off[1]
        print(f"{key}: without the feed {off[0] * scale:.3f}..{off[1] * scale:.3f}{unit}, with it "
              f"{on[0] * scale:.3f}..{on[1] * scale:.3f}{unit} ({'within the spread or better' if ok else 'WORSE'})")
    cpu = spread(True, "feed_cpu")
    if cpu is not None:
        print(f"feed CPU: {100 * cpu[0]:.2f}..{100 * cpu[1]:.2f} % of a core (target < 5 %)")
    page = spread(True, "client_cpu")
    if page is not None:
        print(f"page CPU (headless Chromium, all its processes): {100 * page[0]:.2f}..{100 * page[1]:.2f} % of a core")
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
