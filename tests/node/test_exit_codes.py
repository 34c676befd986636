"""The exit-code table (``hybrid_common.errors.CONSOLE_SCRIPTS``) against the console scripts as real processes.

Every console script of the five ``setup.py`` files has a row, the README shows the table as rendered from the data,
and every script, started as a process through ``tests/ros_harness.py`` (its environment, a claimed domain per
process): ``--help`` exits 0 with its usage; an invalid input exits 2 naming the field; SIGINT and SIGTERM once it
runs give the codes of its row.  The processes of each check run a few at a time.
"""

from __future__ import annotations

import re
import signal
import subprocess
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.errors import CONSOLE_SCRIPTS, ExitCode, exit_code_tables
from identification_synthetic import synthetic_record
from ros_harness import BIN, NodeProcess, claim_domain, free_tcp_port, free_udp_ports, ros_env

# may run beside another test (pytest.ini, marker parallel): exit codes, generous readiness waits
pytestmark = pytest.mark.parallel

ROOT = Path(__file__).resolve().parents[2]
PARALLEL = 4  # processes at a time (2 shared cores: enough to overlap start-up waits)


def _entry_points() -> dict[str, str]:
    """``name -> module:function`` of every ``console_scripts`` entry in ``src/*/setup.py``, read as text."""
    found: dict[str, str] = {}
    for setup in sorted((ROOT / "src").glob("*/setup.py")):
        for name, target in re.findall(r'"([\w-]+)\s*=\s*([\w.]+:\w+)"', setup.read_text()):
            assert name not in found, f"{name} declared twice"
            found[name] = target
    return found


def _run_all(jobs: list[Callable[[], str | None]]) -> list[str]:
    """Run the jobs ``PARALLEL`` at a time; the failure messages (``None``: passed)."""
    with ThreadPoolExecutor(PARALLEL) as pool:
        return [msg for msg in pool.map(lambda job: job(), jobs) if msg]


def test_every_console_script_has_one_row() -> None:
    scripts = _entry_points()
    assert len(scripts) >= 10, scripts  # the setup.py parse found them all (10 before hybrid-identify)
    assert set(scripts) == set(CONSOLE_SCRIPTS), set(scripts) ^ set(CONSOLE_SCRIPTS)
    for name, row in CONSOLE_SCRIPTS.items():
        assert (BIN / name).is_file(), f"{name} is not installed beside {BIN}"
        assert ExitCode.OK in row.codes and ExitCode.INVALID_INPUT in row.codes, name
        assert {row.on_sigint, row.on_sigterm} <= set(row.codes), name
        # the convention: a node ends normally on a signal, a program with a result reports the interruption
        expected = (0, 0) if row.kind == "node" else (130, 143)
        assert (row.on_sigint, row.on_sigterm) == expected, name


def test_readme_shows_the_table_as_data() -> None:
    readme = (ROOT / "README.md").read_text()
    assert exit_code_tables() in readme


@pytest.mark.timeout(240)
def test_help_exits_0_with_the_usage(tmp_path: Path, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)

    def check(name: str) -> str | None:
        r = subprocess.run([str(BIN / name), "--help"], env=env, cwd=tmp_path, capture_output=True, text=True,
                           timeout=120, stdin=subprocess.DEVNULL)
        if r.returncode != 0 or not r.stdout.startswith(f"usage: {name}"):
            return f"{name} --help: exit {r.returncode}\n{r.stdout[-500:]}{r.stderr[-1500:]}"
        return None

    failures = _run_all([lambda n=name: check(n) for name in CONSOLE_SCRIPTS])
    assert not failures, "\n\n".join(failures)
    assert list(tmp_path.glob("*.mcap")) == []  # hybrid-record --help records nothing


#: Per console script: arguments that are invalid, and the field the message must name.
INVALID: dict[str, tuple[list[str], str]] = {
    "hybrid-design": (["--gamma1", "-1"], "--gamma1"),
    "hybrid-design-node": (["--ros-args", "-p", "model:=lu-skelton-5story", "-p", "gamma1:=-1.0"], "gamma1"),
    "structure-sim": (["--ros-args", "-p", "sample_rate:=-5.0"], "sample_rate"),
    "testbed-bridge": (["--ros-args", "-p", "sample_rate:=-5.0"], "sample_rate"),
    "fake-daq": (["--sample-rate", "-5"], "--sample-rate"),
    "active-controller": ([], "design_file"),
    "hybrid-testbed": (["--sample-rate", "-5"], "--sample-rate"),
    "hybrid-evaluate": (["--gamma1", "-1", "--scheduler", "serial"], "--gamma1"),
    "hybrid-identify": (["missing.npz", "--model", "lab-5story-si", "--out", "identified.yaml"], "record"),
    "hybrid-record": (["--ros-args", "-p", "flush_every:=0"], "flush_every"),
    # the bridge's configure fails before its real-time publisher exists: the error, not a Traceback from close()
    "hybrid-control-host": (["--plant", "bridge", "--ros-args", "-p", "keepalive_period:=-1.0"], "keepalive_period"),
    "hybrid-live": (["--rate", "-5"], "--rate"),
}


@pytest.mark.timeout(300)
def test_invalid_input_exits_2_naming_the_field(tmp_path: Path, ros_domain: int) -> None:
    assert set(INVALID) == set(CONSOLE_SCRIPTS)
    env = ros_env(tmp_path, ros_domain)

    def check(name: str) -> str | None:
        args, fieldname = INVALID[name]
        r = subprocess.run([str(BIN / name), *args], env=env, cwd=tmp_path, capture_output=True, text=True,
                           timeout=150, stdin=subprocess.DEVNULL)
        if r.returncode != ExitCode.INVALID_INPUT or fieldname not in r.stderr or "Traceback" in r.stderr:
            return f"{name} {' '.join(args)}: exit {r.returncode}, field {fieldname!r}\n{r.stderr[-1500:]}"
        return None

    failures = _run_all([lambda n=name: check(n) for name in CONSOLE_SCRIPTS])
    assert not failures, "\n\n".join(failures)


@dataclass
class Running:
    """How to start a console script so that it keeps running, and the output that says it runs."""

    args: Callable[[Path, Path], list[str]]  # (tmp dir, design file) -> arguments
    ready: str  # regex on its output: started (a node: constructed, its signal handling in place)


def _ports_args(flag_a: str, flag_b: str) -> list[str]:
    a, b = free_udp_ports(2)
    return [flag_a, str(a), flag_b, str(b)]


def _long_record(tmp: Path) -> str:
    """A 60 s white-noise record of the lab building (its fit runs for seconds: long enough to be signalled)."""
    path = tmp / "long.record.npz"
    np.savez(path, **synthetic_record(seconds=60.0, fs=500.0))
    return str(path)


RUNNING: dict[str, Running] = {
    "hybrid-design": Running(lambda tmp, d: ["--mode", "hybrid", "--gamma1", "10", "--no-plots", "--out",
                                             str(tmp / "hybrid.yaml")], r"(?m)^it +0 "),
    "hybrid-design-node": Running(lambda tmp, d: ["--ros-args", "-p", f"design_file:={d}", "-p", "push_to_sim:=''",
                                                  "-p", "push_to_controller:=''"], r"\[hybrid_design\]"),
    "structure-sim": Running(lambda tmp, d: [], r"\[structure_sim\]"),
    "testbed-bridge": Running(lambda tmp, d: ["--ros-args", "-p", f"listen_port:={free_udp_ports(1)[0]}", "-p",
                                              f"daq_port:={free_udp_ports(1)[0]}"], r"\[testbed_bridge\]"),
    "fake-daq": Running(lambda tmp, d: _ports_args("--port", "--bridge-port"), r"fake_daq: model "),
    "active-controller": Running(lambda tmp, d: ["--ros-args", "-p", f"design_file:={d}"], r"\[active_controller\]"),
    "hybrid-testbed": Running(lambda tmp, d: ["--design", str(d)], r"hybrid-testbed: started "),
    "hybrid-evaluate": Running(lambda tmp, d: ["--design", str(d), "--scheduler", "serial"], r"cases: "),
    "hybrid-identify": Running(lambda tmp, d: [_long_record(tmp), "--model", "lab-5story-si", "--out",
                                               str(tmp / "identified.yaml")], r"hybrid-identify: fitting "),
    "hybrid-record": Running(lambda tmp, d: ["--ros-args", "-p", f"output:={tmp / 'rec.mcap'}"], r"recording "),
    "hybrid-control-host": Running(lambda tmp, d: ["--plant", "sim", "--ros-args", "-p", f"design_file:={d}"],
                                   r"\[active_controller\]"),
    "hybrid-live": Running(lambda tmp, d: ["--live", f"127.0.0.1:{free_tcp_port()}", "--live-page",
                                           str(free_tcp_port()), "--model", "lu-skelton-5story"], r"feed ws://"),
}


@pytest.mark.timeout(600)
def test_sigint_and_sigterm_once_running_give_the_documented_code(tmp_path: Path,
                                                                   paper_active_design_file: Path) -> None:
    assert set(RUNNING) == set(CONSOLE_SCRIPTS)

    def check(name: str, sig: signal.Signals) -> str | None:
        row = CONSOLE_SCRIPTS[name]
        want = row.on_sigint if sig == signal.SIGINT else row.on_sigterm
        work = tmp_path / f"{name}.{sig.name}"
        work.mkdir()
        with claim_domain() as domain:
            proc = NodeProcess(str(BIN / name), ros_env(work, domain), work,
                               args=RUNNING[name].args(work, paper_active_design_file))
            ready = re.compile(RUNNING[name].ready)
            end = 90.0
            waited = 0.0
            while waited < end and proc.alive() and not ready.search(proc.output()):
                proc.wait(0.1)
                waited += 0.1
            if not ready.search(proc.output()):
                code = proc.stop(signal.SIGKILL, 5.0)
                return f"{name}: never ready ({RUNNING[name].ready!r}), exit {code}\n{proc.tail()}"
            code = proc.stop(sig, timeout=40.0)
        if code != want:
            return f"{name} {sig.name}: exit {code}, documented {int(want)}\n{proc.tail()}"
        return None

    failures = _run_all([lambda n=name, s=sig: check(n, s) for name in CONSOLE_SCRIPTS
                         for sig in (signal.SIGINT, signal.SIGTERM)])
    assert not failures, "\n\n".join(failures)


@pytest.mark.timeout(120)
def test_the_bridge_refuses_pre_test_checks_in_lock_step(tmp_path: Path, ros_domain: int) -> None:
    """The checks measure a free-running DAQ (its frame rate, its round trip at rest); a lock-step DAQ steps on
    the answers.  Asking for both is invalid input, naming the two parameters, before anything is bound."""
    r = subprocess.run([str(BIN / "testbed-bridge"), "--ros-args", "-p", "lockstep:=true", "-p", "pretest:=true",
                        "-p", f"listen_port:={free_udp_ports(1)[0]}"], env=ros_env(tmp_path, ros_domain),
                       cwd=tmp_path, capture_output=True, text=True, timeout=100, stdin=subprocess.DEVNULL)
    assert r.returncode == ExitCode.INVALID_INPUT, (r.returncode, r.stderr[-1500:])
    assert "pretest" in r.stderr and "lockstep" in r.stderr and "Traceback" not in r.stderr, r.stderr[-1500:]
