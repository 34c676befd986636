"""DAQ mode (issue 15, items 1-4): ``hybrid-testbed --plant daq`` against a DAQ it does not start.

The test starts ``fake-daq`` itself -- its own building (lab-5story-si with every story 15 % softer and sensor
noise, a model file the launcher never sees), injected sensor offsets, a pre-roll at rest -- then runs the launcher
knowing only the DAQ's address.  Checked against the fake DAQ's own truth (its record), never against the
launcher's output alone: the checks pass, the tare equals the injected offsets, the launcher arms only after them
(no force before: shadow rows), the run ends at ``--duration`` with the disarm ramp (the ``j``-th answer the law's
command times ``1 - j / round(disarm_ramp_s * rate)``, computed here), the bridge's record equals the truth sample
by sample (the forces identical), the accounting adds up.  With ``--arm manual`` the operator's go is refused until
the checks and the tare passed, and a run ended by the DAQ's silence sends one zero frame.  Each failed check (a
dead channel, a wrong rate, an offset beyond the tare limit, a channel map that does not fit the design) refuses
to arm with its reason and exit code 5, no force ever commanded.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.constants import G_STD
from hybrid_common.contract import CONTROL_MODES
from hybrid_common.errors import ExitCode
from hybrid_common.model import load_model
from hybrid_testbed.testbed_config import PLANT_ENV
from hybrid_testbed.testbed_summary import story_drifts
from ros_harness import BIN, ProcessGroup, TopicObserver, free_udp_ports
from structure_sim.daq_channels import ChannelMap
from structure_sim.simulation import simulate

from hybrid_common import contract

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "src" / "hybrid_common" / "hybrid_common" / "data" / "models" / "lab-5story-si.yaml"
RATE = 500.0
PRE_ROLL_S = 3.0  # the fake DAQ's table at rest before the ground motion (check 1 s + tare 1 s + arming)
RUN_S = 1.5  # the launcher's --duration: the run phase ends during the ground motion
RAMP_N = 250  # round(disarm_ramp_s * RATE) samples of the default 0.5 s ramp, by hand
NOISE = 1e-5  # m, m/s: the fake building's sensor noise
OFFSETS = {"floor_1.position": 0.004, "floor_3.velocity": -0.002, "ground.acceleration": 0.05,
           "response.floor_2.position": 0.003}
CHECKS = {"frame_rate", "frame_gap", "channel_count", "finite", "alive", "saturated", "noise_floor", "round_trip",
          "tare"}
#: real-time scheduling for the fake DAQ where permitted: it stands in for a DAQ's hardware clock (2 shared cores)
CHRT = ["chrt", "-f", "50"] if shutil.which("chrt") and subprocess.run(
    ["chrt", "-f", "50", "true"], capture_output=True).returncode == 0 else []

pytestmark = pytest.mark.timeout(300)


def _building(tmp: Path) -> Path:
    """The fake DAQ's building: lab-5story-si, every story 15 % softer, sensor noise ``NOISE``."""
    data = yaml.safe_load(MODEL.read_text())
    data["name"] = "lab-table-as-built"
    for floor in data["floors"]:
        floor["story_stiffness"] = 0.85 * float(floor["story_stiffness"])
    data["sensors"]["noise"] = NOISE
    path = tmp / "as_built.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _start_daq(group: ProcessGroup, tmp: Path, daq_port: int, bridge_port: int, *extra: str,
               rate: float = RATE, pre_roll: float = PRE_ROLL_S, duration: float = 2.0) -> None:
    args = ["--model", str(_building(tmp)), "--sample-rate", repr(rate), "--ground-motion", "el_centro",
            "--pga-g", "0.15", "--duration", repr(duration), "--pre-roll", repr(pre_roll), "--port", str(daq_port),
            "--bridge-port", str(bridge_port), "--exit-on-end", "--record-file", str(tmp / "fake.record.npz"),
            "--summary-file", str(tmp / "fake.summary.json"), *extra]
    proc = group.start("fake-daq", args=args)
    if CHRT:
        subprocess.run([*CHRT[:2], "-p", CHRT[2], str(proc.pid)], capture_output=True)


def _argv(tmp: Path, design: Path, daq_port: int, bridge_port: int, *extra: str) -> list[str]:
    return [str(BIN / "hybrid-testbed"), "lab-5story-si", "--plant", "daq", "--design", str(design), "--daq-port",
            str(daq_port), "--listen-port", str(bridge_port), "--json", "--out", str(tmp / "out"), *extra]


def _launch(env: dict[str, str], tmp: Path, design: Path, daq_port: int, bridge_port: int,
            *extra: str, duration: float = 0.0) -> tuple[subprocess.CompletedProcess, dict]:
    r = subprocess.run(_argv(tmp, design, daq_port, bridge_port, "--duration", repr(duration), "--quiet", *extra),
                       env=env, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
    return r, (json.loads(r.stdout) if r.stdout.strip() else {})


def _wait_daq(group: ProcessGroup) -> None:
    assert group["fake-daq"].wait(60) == 0, group["fake-daq"].tail()


def test_daq_mode_checks_pass_tare_equals_the_offsets_and_the_record_is_the_daqs_truth(
        tmp_path: Path, ros_env: dict[str, str], lab_active_design: Path) -> None:
    daq_port, bridge_port = free_udp_ports(2)
    with ProcessGroup(ros_env, tmp_path / "logs") as group:
        _start_daq(group, tmp_path, daq_port, bridge_port, *[f"--offsets={k}={v!r}" for k, v in OFFSETS.items()])
        r, s = _launch(ros_env, tmp_path, lab_active_design, daq_port, bridge_port, "--record",
                       str(tmp_path / "run.mcap"), duration=RUN_S)
        _wait_daq(group)
    assert r.returncode == 0, r.stderr[-3000:]
    # no fake-daq child: the launcher knew only the address
    logs = tmp_path / "out" / "logs"
    assert not (logs / "fake_daq.log").exists() and "fake_daq" not in s["run"]["exit_codes"]
    assert {c["name"] for c in s["checks"]} == CHECKS and all(c["ok"] for c in s["checks"]), s["checks"]
    assert all(set(c) >= {"name", "value", "limit", "ok"} for c in s["checks"])
    assert s["refused"] == "" and s["end_reason"] == "duration"
    # the tare: the injected offsets (raw = physical with the default map), within the noise of a 1 s mean
    for name, offset in s["tare"].items():
        assert offset == pytest.approx(OFFSETS.get(name, 0.0), abs=5 * NOISE / np.sqrt(RATE) + 1e-12), name

    rec = np.load(logs / "testbed_bridge.record.npz")
    truth = np.load(tmp_path / "fake.record.npz")
    assert {"sample", "seq", "t_arrival", "raw", "values", "force", "t_sent", "mode"} <= set(rec.files)
    sample, mode, names = rec["sample"], rec["mode"], [str(n) for n in rec["value_names"]]
    run = mode >= 2
    armed = s["armed_at_sample"]
    assert np.bincount(mode[~run]).tolist() == [round(RATE), round(RATE)]  # 1 s check, 1 s tare
    # armed only after the checks and the tare passed (the launcher waits for the bridge's pre-test status): the
    # first run rows are in shadow, zero force sent; armed at rest, before the ground motion starts
    first_run = int(sample[run][0])
    assert first_run < armed < PRE_ROLL_S * RATE, (first_run, armed)  # the DAQ's sample 0 starts its pre-roll
    shadow = run & (sample < armed)
    assert np.all(mode[shadow] == CONTROL_MODES.index("shadow")) and np.all(rec["force"][shadow] == 0.0)
    # no force before the arming: the DAQ applied none (its own record)
    assert np.all(truth["force"][:armed] == 0.0)
    # the end at --duration: RUN_S of run phase, then the disarm ramp on the frames that follow
    ramp = run & (sample >= first_run + round(RUN_S * RATE))
    j = sample[ramp] - (first_run + round(RUN_S * RATE)) + 1
    assert j.tolist() == list(range(1, RAMP_N + 1)) and s["disarmed_at_sample"] == int(sample[ramp][0])
    assert int(sample[-1]) == int(sample[ramp][-1])  # the run ended where the ramp reached zero
    assert np.all(mode[ramp][:-1] == CONTROL_MODES.index("disarming"))
    factor = 1.0 - j / RAMP_N  # the law's command (the controller's) times the ramp, zero at the N-th
    np.testing.assert_allclose(rec["force"][ramp], rec["command"][ramp] * factor[:, None], rtol=1e-12, atol=0)
    assert np.all(rec["force"][ramp][-1] == 0.0) and np.abs(rec["command"][ramp][:5]).max() > 0.0
    armed_rows = run & (sample >= armed) & ~ramp
    assert np.all(mode[armed_rows] == CONTROL_MODES.index("armed"))
    np.testing.assert_array_equal(rec["force"][armed_rows], rec["command"][armed_rows])
    # the forces: each one the DAQ applied is the one the bridge recorded for the sample it answers
    row_of = {int(k): i for i, k in enumerate(sample)}
    ci = truth["command_index"]
    applied = [k for k in range(ci.size) if ci[k] >= 0]
    assert applied and all(int(ci[k]) in row_of for k in applied)
    sent = np.array([rec["force"][row_of[int(ci[k])]] for k in applied])
    assert np.array_equal(sent, truth["force"][applied])
    # the tared values of the run: the DAQ's true response and ground (offsets removed)
    ks = sample[run]
    for quantity, field in (("position", "q"), ("velocity", "qdot")):
        cols = [names.index(f"response.floor_{i}.{quantity}") for i in range(1, 6)]
        off = np.array([s["tare"][names[c]] - OFFSETS.get(names[c], 0.0) for c in cols])
        np.testing.assert_allclose(rec["values"][run][:, cols] + off, truth[field][ks], atol=1e-12)
    ground = rec["values"][run][:, names.index("ground.acceleration")]
    np.testing.assert_allclose(ground, truth["a_g"][ks], atol=1e-12)
    # the hybrid row is the run phase of that record: peak drift from the truth
    peak = float(np.max(np.abs(story_drifts(truth["q"][ks]))))
    assert s["rows"]["hybrid"]["peak_drift"] == pytest.approx(peak, rel=1e-9)
    assert s["rows"]["hybrid"]["samples"] == int(run.sum())
    # the accounting: recomputed from the record, consistent with what the DAQ saw
    rt, dt = s["run"]["realtime"], 1.0 / RATE
    t_arr, t_sent = rec["t_arrival"][run], rec["t_sent"][run]
    assert rt["samples"] == int(run.sum())
    assert rt["commands_on_time"] + rt["commands_late"] + rt["commands_missing"] == rt["samples"]
    assert rt["host_late"] == int(np.sum(t_sent - t_arr > dt)) and rt["host_late"] <= rt["commands_late"]
    assert rt["daq_late"] is not None and 0 <= rt["daq_late"] <= rt["samples"]
    assert rt["commands_missing"] == int(np.sum(~np.isfinite(t_sent)))
    # every run sample whose own answer the DAQ applied on time was answered by the bridge
    assert np.all(np.isfinite(t_sent[ci[ks] == ks]))
    _check_recorded_status(tmp_path / "run.mcap", logs, s)
    # hybrid-evaluate reads the same record: J1 = peak drift over the bare design model's under the measured motion
    ev = subprocess.run([str(BIN / "hybrid-evaluate"), "--run", str(logs / "testbed_bridge.record.npz"), "--design",
                         str(lab_active_design), "--json"], env=ros_env, capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr[-2000:]
    model = load_model("lab-5story-si")
    bare_q, _acc = simulate(dataclasses.replace(model, devices=()), truth["a_g"][ks], dt, None)
    j1 = peak / float(np.max(np.abs(story_drifts(bare_q[:, :5]))))
    assert json.loads(ev.stdout)["criteria"]["J1"] == pytest.approx(j1, rel=1e-9)


def _check_recorded_status(mcap: Path, logs: Path, s: dict) -> None:
    """The --record file of a DAQ-mode run: the pre-test phases (latched), every structure/realtime_status the bridge
    sent, the last one the --json summary's figures (sent when the run ended), and the controller's modes (not armed
    during the checks and the tare, armed after)."""
    from hybrid_testbed.mcap_reader import read_messages

    res = read_messages(mcap)
    assert res.complete and not res.error, res.error
    phases = [json.loads(m.decoded.data)["phase"] for m in res.topic("/testbed_bridge/pretest")]
    assert phases == ["check", "tare", "passed"], phases
    rt = [{kv.key: kv.value for kv in m.decoded.status[0].values} for m in res.topic("/structure/realtime_status")]
    bridge = json.loads((logs / "testbed_bridge.summary.json").read_text())
    assert len(rt) == bridge["realtime_status_published"] >= 2, (len(rt), bridge["realtime_status_published"])
    for key in ("samples", "commands_on_time", "commands_late", "commands_missing", "max_command_age_samples",
                "safe_hold_episodes", "host_late", "daq_late"):
        v = s["run"]["realtime"][key]
        assert rt[-1][key] == ("" if v is None else str(v)), (key, rt[-1], s["run"]["realtime"])
    assert float(rt[-1]["on_time_fraction"]) == s["run"]["realtime"]["on_time_fraction"]
    modes = [kv.value for m in res.topic("/controller/status") for kv in m.decoded.status[0].values if kv.key == "mode"]
    assert modes and modes[0] != "armed" and "armed" in modes, modes


def _read_until(proc: subprocess.Popen, pattern: str, timeout: float) -> str:
    """The launcher's stderr up to the first line with ``pattern`` ('' when it never came)."""
    text, end = "", time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
        text += line
        if pattern in line:
            return text
    return ""


def test_manual_arm_is_refused_until_the_checks_passed_and_a_silent_daq_ends_the_run(
        tmp_path: Path, ros_env: dict[str, str], lab_active_design: Path) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    daq_port, bridge_port = free_udp_ports(2)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = Node("operator", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    cli = node.create_client(Trigger, "/hybrid_testbed_recorder/arm")

    def go() -> Trigger.Response:
        fut = cli.call_async(Trigger.Request())
        ex.spin_until_future_complete(fut, timeout_sec=20.0)
        assert fut.result() is not None
        return fut.result()

    with ProcessGroup(ros_env, tmp_path / "logs") as group:
        _start_daq(group, tmp_path, daq_port, bridge_port)
        proc = subprocess.Popen(_argv(tmp_path, lab_active_design, daq_port, bridge_port, "--arm", "manual"),
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                stdin=subprocess.DEVNULL)
        try:
            text = _read_until(proc, "pre-test: checks", 120.0)
            assert text, proc.stderr.read() if proc.poll() is not None else "no pre-test line"
            assert cli.wait_for_service(timeout_sec=20.0)
            early = go()  # during the checks: no prompt yet, the go is refused and says why
            assert not early.success and "pre-test checks" in early.message, early.message
            text += _read_until(proc, "waiting for the operator to arm", 60.0)
            assert "pre-test checks and tare passed" in text and "waiting for the operator" in text, text
            assert text.index("pre-test checks and tare passed") < text.index("waiting for the operator"), text
            late = go()
            assert late.success, late.message
            stdout, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
        _wait_daq(group)
    assert proc.returncode == 0, text + stderr[-3000:]
    s = json.loads(stdout)
    assert s["arm"] == "manual" and s["end_reason"] == "daq_gap" and all(c["ok"] for c in s["checks"])
    rec = np.load(tmp_path / "out" / "logs" / "testbed_bridge.record.npz")
    truth = np.load(tmp_path / "fake.record.npz")
    sample, mode = rec["sample"], rec["mode"]
    armed = s["armed_at_sample"]
    run = mode >= 2
    assert int(sample[run][0]) < armed < PRE_ROLL_S * RATE  # armed by the operator, after the checks, at rest
    assert np.all(rec["force"][run & (sample < armed)] == 0.0) and np.all(truth["force"][:armed] == 0.0)
    # the DAQ went silent (its record ended): no frame left to ramp on, one zero frame, applied from its next sample
    assert s["disarmed_at_sample"] == int(sample[-1]) + 1 and np.all(mode[run & (sample >= armed)] == 2)


def _dead_channel_maps(tmp: Path) -> tuple[Path, Path]:
    """The fake DAQ sends floor_1.position on a 25th channel; the launcher's map reads it from channel 0, which
    the DAQ leaves at 0: a dead channel."""
    default = ChannelMap.default(load_model("lab-5story-si")).to_dict()
    daq = json.loads(json.dumps(default))
    daq["sensor_frame"]["channels"] = 25
    daq["sensor_frame"]["map"][0]["channel"] = 24
    host = json.loads(json.dumps(default))
    host["sensor_frame"]["channels"] = 25
    paths = tmp / "daq_map.yaml", tmp / "host_map.yaml"
    paths[0].write_text(yaml.safe_dump(daq))
    paths[1].write_text(yaml.safe_dump(host))
    return paths


@pytest.mark.parametrize("case", ["dead_channel", "wrong_rate", "offset_beyond_limit", "channel_map_mismatch"])
def test_a_failed_check_refuses_the_run_with_its_reason_and_exit_5(tmp_path: Path, ros_env: dict[str, str],
                                                                    lab_active_design: Path, case: str) -> None:
    daq_port, bridge_port = free_udp_ports(2)
    daq_args: list[str] = []
    host_args: list[str] = []
    rate = RATE
    record: dict[str, float] = {}  # the fake DAQ's pre-roll and duration, when not the defaults
    if case == "dead_channel":
        daq_map, host_map = _dead_channel_maps(tmp_path)
        daq_args, host_args = ["--channel-map", str(daq_map)], ["--channel-map", str(host_map)]
        failed = "alive"
    elif case == "wrong_rate":
        rate, failed = 400.0, "frame_rate"
    elif case == "offset_beyond_limit":
        daq_args, failed = ["--offsets", "floor_2.position=0.05"], "tare"
    else:
        bad = tmp_path / "normalised_map.yaml"
        bad.write_text("units: normalised\nsensor_frame: [floor_1.position]\nactuator_frame: [story_1.tendon]\n")
        host_args, failed = ["--channel-map", str(bad)], "channel_map"
        daq_args = ["--wait-timeout", "1"]  # no bridge ever comes: the DAQ runs its record alone
        # refused before anything starts: no check needs the pre-roll, a short record (0.7 s, not 5 s) to wait for
        record = {"pre_roll": 0.5, "duration": 0.2}
    with ProcessGroup(ros_env, tmp_path / "logs") as group:
        _start_daq(group, tmp_path, daq_port, bridge_port, *daq_args, rate=rate, **record)
        r, s = _launch(ros_env, tmp_path, lab_active_design, daq_port, bridge_port, *host_args)
        _wait_daq(group)
    assert r.returncode == ExitCode.CHECKS_FAILED, r.stderr[-3000:]
    bad_checks = [c for c in s["checks"] if not c["ok"]]
    assert bad_checks and bad_checks[0]["name"] == failed, s["checks"]
    assert s["refused"].startswith(f"pre-test check {failed} failed: ") and bad_checks[0]["reason"] in s["refused"]
    assert s["armed_at_sample"] is None and "hybrid" not in s["rows"]
    # no force ever commanded: the DAQ applied none
    truth = np.load(tmp_path / "fake.record.npz")
    assert np.all(truth["force"] == 0.0)
    if case == "channel_map_mismatch":  # refused before anything started
        assert "units" in s["refused"] and not (tmp_path / "out" / "logs" / "control_host.log").exists()


def _readme_commands(marker: str) -> list[str]:
    """The commands of the README's first ``bash`` block after ``marker``: comments dropped, continued lines
    joined, otherwise verbatim."""
    text = (ROOT / "README.md").read_text()
    start = text.index("```bash", text.index(marker)) + len("```bash")
    commands, line_so_far = [], ""
    for line in text[start:text.index("```", start)].splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        line_so_far += line.rstrip()
        if line_so_far.endswith("\\"):
            line_so_far = line_so_far[:-1]
            continue
        commands.append(" ".join(line_so_far.split()))
        line_so_far = ""
    return commands


def test_the_readme_two_terminal_example_runs_as_written(tmp_path: Path, ros_env: dict[str, str]) -> None:
    """The README's DAQ example, its two commands run as written (in a directory whose ``examples`` is the
    repository's, so ``out/`` is the test's): both exit 0, the checks pass, the tare is the offsets the DAQ command
    injects (raw units converted here: mm -> m, g -> m/s^2), and the table as built (15 % softer) shows in the
    prediction error, as the README says."""
    commands = _readme_commands("Two terminals, from the repository's root")
    assert [c.split()[0] for c in commands] == ["fake-daq", "hybrid-testbed"], commands
    daq_cmd, host_cmd = commands
    config = yaml.safe_load((ROOT / "examples" / "lab_daq_test.yaml").read_text())
    for port in (config["daq_port"], config["listen_port"]):  # fixed ports: say so if something else holds one
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError as exc:
                pytest.fail(f"UDP port {port} of the README example is in use on this machine: {exc}")
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    env = {k: v for k, v in ros_env.items() if k != PLANT_ENV}  # as a user runs it: the config's plant
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', os.environ.get('PATH', ''))}"
    # the control PC's live real-time figures (structure/realtime_status), watched as hybrid-live would
    observer = TopicObserver(int(ros_env["ROS_DOMAIN_ID"]), "realtime_watch",
                             {f"/{contract.REALTIME_STATUS}": DiagnosticArray}, qos=contract.qos())
    daq = subprocess.Popen(["bash", "-c", daq_cmd], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    try:
        proc = subprocess.Popen(["bash", "-c", host_cmd + " --json"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        # (the launcher's output is small: it fits the pipes while the observer spins)
        observer.spin_until(lambda: proc.poll() is not None, 240.0)
        observer.spin_for(0.5)
        out, err = proc.communicate(timeout=30)
        host = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
        try:
            daq_out, _ = daq.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            daq_out = ""
    finally:
        observer.close()
        if daq.poll() is None:
            daq.kill()
            daq_out += daq.communicate()[0]
    assert host.returncode == 0, host.stderr[-3000:]
    assert daq.returncode == 0, f"the DAQ: {daq_out[-2000:]}\nthe host: {host.stderr[-2000:]}"
    s = json.loads(host.stdout)
    assert json.loads((tmp_path / "out" / "daq_run" / "summary.json").read_text())["tare"] == s["tare"]
    assert s["plant"] == "daq" and s["refused"] == "" and all(c["ok"] for c in s["checks"]), s["checks"]
    offsets = dict(a.split("=", 1) for a in re.findall(r"--offsets (\S+)", daq_cmd))
    assert set(offsets) == {"floor_1.position", "ground.acceleration"}, offsets
    assert s["tare"]["floor_1.position"] == pytest.approx(float(offsets["floor_1.position"]) * 1e-3, abs=5e-5)
    assert s["tare"]["ground.acceleration"] == pytest.approx(float(offsets["ground.acceleration"]) * G_STD,
                                                             abs=5e-3)
    untouched = [v for k, v in s["tare"].items() if k not in offsets and not k.endswith("acceleration")]
    assert max(abs(v) for v in untouched) < 5e-5, s["tare"]  # the as-built's sensor noise only
    # the design model is not the table: a 15 % softer building is a visible prediction error on every story
    assert len(s["prediction_nrmse"]) == 5 and min(s["prediction_nrmse"]) > 0.05, s["prediction_nrmse"]
    assert s["rows"]["hybrid"]["peak_drift"] < s["rows"]["uncontrolled"]["peak_drift"], s["rows"]
    # the live figures: so far as they went (each a count of the same samples), the last one the summary's
    rt = s["run"]["realtime"]
    statuses = [{kv.key: kv.value for kv in m.status[0].values}
                for m in observer.messages[f"/{contract.REALTIME_STATUS}"]]
    assert len(statuses) >= 0.9 * 10.0 * (rt["samples"] / 500.0 - 1.0), (len(statuses), rt["samples"])
    samples = [int(st["samples"]) for st in statuses]
    assert samples == sorted(samples), samples
    for st in statuses:
        assert int(st["commands_on_time"]) + int(st["commands_late"]) + int(st["commands_missing"]) \
            == int(st["samples"]), st
    last = statuses[-1]
    for key in ("samples", "commands_on_time", "commands_late", "commands_missing", "max_command_age_samples",
                "host_late", "daq_late"):
        assert last[key] == ("" if rt[key] is None else str(rt[key])), (key, last[key], rt[key])
    assert float(last["on_time_fraction"]) == rt["on_time_fraction"], (last, rt)
