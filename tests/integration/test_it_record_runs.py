"""Recordings that lose nothing silently and runs that cannot cross, on one live 1 kHz lock-step run (issue 18).

One module-scoped run of ``hybrid-testbed`` (lab-5story-si, active design, 1 kHz lock-step, El Centro at 0.15 g)
with, beside it:

* recorder A, started by hand before the run: complete, or it exits 4 with a count of what it lost that matches
  what the nodes say they published (per topic: received + lost = published; the plant's and controller's
  summaries);
* recorder B on A's file: refused at once (exit 2), A's file unharmed;
* recorder C under a 64 KiB file size limit (``RLIMIT_FSIZE``, the disk-full path without a root mount): exit 1, a
  clear error, the file readable by the standard reader up to its last flush;
* a second ``hybrid-testbed`` in the same domain and namespace, started while the first runs: refused at start,
  naming the running testbed by its run id;
* a process publishing commands of another run (``header.frame_id`` another run id, 50 kN per story) on the run's
  ``actuators/command`` while it runs: every one ignored and counted by the plant (``commands.foreign_run``), and
  none applied: the force in the plant's record at every sample is its own run's command answering that sample.
"""

from __future__ import annotations

import json
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_harness import claim_domain
from ros_harness import ros_env as harness_env

BIN = Path(sys.executable).parent
RATE = 1000.0
DURATION = 5.0  # long enough that the second testbed and the foreign publisher start while the run runs
N = int(DURATION * RATE) + 1
FOREIGN = 50  # commands of another run
FSIZE_LIMIT = 64 * 1024
PLANT_TOPICS = ("/structure/sensors", "/structure/response", "/structure/ground_acceleration")
CONTROLLER_TOPICS = ("/actuators/command", "/controller/floor_forces", "/actuators/tendon_tension")


#: Publishes FOREIGN commands of run "foreign-run-1" on /actuators/command while the run runs: once a
#: /structure/response arrived (the lock-step run has started) and at least argv[2] subscriptions matched (the
#: plant's and recorder A's: a recorder cannot count the messages of a writer it never matched); prints how many
#: it published.
FOREIGN_PUBLISHER = f"""
import sys, time
import rclpy
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("foreign_commander")
pub = node.create_publisher(JointState, "/actuators/command", QoSProfile(depth=100))
seen = []
node.create_subscription(JointState, "/structure/response", lambda m: seen.append(1), QoSProfile(depth=10))
print("waiting", flush=True)
end = time.monotonic() + 120
while (not seen or pub.get_subscription_count() < int(sys.argv[2])) and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
names = sys.argv[1].split(",")
for k in range({FOREIGN}):
    m = JointState()
    m.header.frame_id = "foreign-run-1"
    m.header.stamp = node.get_clock().now().to_msg()
    m.name = names
    m.effort = [5.0e4] * len(names)
    pub.publish(m)
    time.sleep(0.001)
end = time.monotonic() + 1.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print("published", {FOREIGN}, "after", len(seen), "responses", flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def _limit_file_size() -> None:  # preexec_fn of recorder C
    resource.setrlimit(resource.RLIMIT_FSIZE, (FSIZE_LIMIT, FSIZE_LIMIT))


def _wait_text(path: Path, pattern: str, timeout: float, proc: subprocess.Popen | None = None) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        text = path.read_text() if path.is_file() else ""
        if re.search(pattern, text) or (proc is not None and proc.poll() is not None):
            return text
        time.sleep(0.1)
    return path.read_text() if path.is_file() else ""


class Session:
    """The processes of the module and what they left."""

    def __init__(self, tmp: Path, env: dict[str, str], design: Path) -> None:
        self.tmp, self.env, self.design = tmp, env, design
        self.procs: list[subprocess.Popen] = []
        self.codes: dict[str, int | None] = {}
        from hybrid_common.design_io import load_design

        self.actuators = [a.name for a in load_design(design).model.actuators]

    def start(self, name: str, argv: list[str], **kw: Any) -> subprocess.Popen:
        log = (self.tmp / f"{name}.log").open("w")
        p = subprocess.Popen(argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                             text=True, **kw)
        self.procs.append(p)
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def recorder(self, name: str, output: Path, **kw: Any) -> subprocess.Popen:
        return self.start(name, [str(BIN / "hybrid-record"), "--ros-args", "-p", f"output:={output}",
                                 "-p", f"summary_file:={self.tmp / (name + '.summary.json')}",
                                 "-p", "flush_every:=100"], **kw)

    def testbed(self, name: str) -> subprocess.Popen:
        return self.start(name, [str(BIN / "hybrid-testbed"), "lab-5story-si", "--design", str(self.design),
                                 "--duration", str(DURATION), "--sample-rate", str(RATE), "--pga-g", "0.15",
                                 "--out", str(self.tmp / name)])

    def summary(self, name: str) -> dict[str, Any]:
        return json.loads((self.tmp / f"{name}.summary.json").read_text())

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory, lab_active_design: Path) -> Any:
    tmp = tmp_path_factory.mktemp("record_runs")
    with claim_domain() as domain:
        env = harness_env(tmp, domain, HYBRID_TESTBED_CACHE=str(tmp / "design_cache"), HYBRID_TESTBED_PLANT="sim")
        s = Session(tmp, env, lab_active_design)
        try:
            rec_a = s.recorder("rec_a", tmp / "a.mcap")
            rec_c = s.recorder("rec_c", tmp / "c.mcap", preexec_fn=_limit_file_size)
            assert "recording" in _wait_text(tmp / "rec_a.log", r"recording \[", 30, rec_a), s.log("rec_a")
            rec_b = s.recorder("rec_b", tmp / "a.mcap")  # the same file, while A writes it
            s.codes["rec_b"] = rec_b.wait(timeout=30)
            _wait_text(tmp / "rec_c.log", r"recording \[", 30, rec_c)
            foreign = s.start("foreign", [sys.executable, "-c", FOREIGN_PUBLISHER, ",".join(s.actuators), "2"])
            _wait_text(tmp / "foreign.log", "waiting", 30, foreign)
            run_a = s.testbed("run_a")
            text = _wait_text(tmp / "run_a.log", r"running \d+ samples", 120, run_a)
            assert re.search(r"running \d+ samples", text), text
            run_b = s.testbed("run_b")  # the same domain and namespace, while A runs
            s.codes["foreign"] = foreign.wait(timeout=60)
            s.codes["run_b"] = run_b.wait(timeout=120)
            s.codes["run_a_alive_after_b"] = run_a.poll()  # None: B was refused while A ran
            s.codes["run_a"] = run_a.wait(timeout=180)
            time.sleep(1.0)  # the recorders take what is still in flight
            for name, p in (("rec_a", rec_a), ("rec_c", rec_c)):
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
                s.codes[name] = p.wait(timeout=60)
            yield s
        finally:
            s.stop_all()


def test_hand_started_recorder_is_complete_or_counts_every_gap(session):
    from hybrid_testbed.mcap_reader import read_messages

    s = session
    assert s.codes["run_a"] == 0, s.log("run_a")
    summary = s.summary("rec_a")
    code = s.codes["rec_a"]
    topics = summary["topics"]
    # what was published, from the nodes' own files: the plant's N samples on every plant topic; the controller's
    # commands (one per sensor sample it got; the plant accepted each), floor forces and tensions with each
    logs = s.tmp / "run_a" / "logs"
    plant = json.loads((logs / "structure_sim.summary.json").read_text())
    ctrl = json.loads((logs / "active_controller.summary.json").read_text())
    # the lock-step start handshake: sample 0 again until answered (plant: repeats), each copy the controller got
    # after the first answered with the same command (controller: repeats_answered), no monitoring for those
    answered = ctrl["commands"] - ctrl["repeats_answered"]
    assert plant["samples"] == N and plant["commands"]["accepted"] == answered >= N - 1, (plant, ctrl)
    published = {**{t: N for t in PLANT_TOPICS}, **{t: answered for t in CONTROLLER_TOPICS}}
    published["/structure/sensors"] += plant["start_handshake"]["repeats"]
    published["/actuators/command"] += ctrl["repeats_answered"] + FOREIGN  # the foreign run's: a second stream
    # the status topics (recorded by default too; no sample index): what their publishers counted they sent
    published.update({"/structure/realtime_status": plant["realtime_status_published"],
                      "/controller/status": ctrl["status_published"]})
    assert plant["realtime_status_published"] == len(range(8, N, 100)) + 1  # 10 Hz of 1 kHz samples, and the last
    for t, n in published.items():
        c = topics[t]
        assert c["restarts"] == (t == "/actuators/command"), (t, c)  # one stream per publisher
        # every message counted: received + lost (gaps, and before the recorder matched the publisher) = published
        assert c["received"] + c["lost"] == n and c["lost"] == c["gaps"] + c["before_start"], (t, c)
    if code == 0:
        assert summary["complete"] and summary["lost"] == 0, summary
    else:  # where messages were lost: exit 4, the count on stderr and in the summary
        assert code == 4, s.log("rec_a")
        assert summary["lost"] == sum(c["lost"] for c in topics.values()) > 0, summary
        assert f"{summary['lost']} messages lost" in s.log("rec_a"), s.log("rec_a")
    res = read_messages(s.tmp / "a.mcap", decode=False)
    assert res.complete and not res.error, res.error
    for t in published:
        assert len(res.topic(t)) == topics[t]["received"], t
    assert summary["written"] == summary["received"] == len(res.messages)


def test_second_recorder_on_the_same_file_is_refused(session):
    from mcap.reader import make_reader

    s = session
    assert s.codes["rec_b"] == 2, s.log("rec_b")
    assert "is being written by another process" in s.log("rec_b"), s.log("rec_b")
    with (s.tmp / "a.mcap").open("rb") as fh:  # A's file: the standard seeking reader opens it whole
        reader = make_reader(fh)
        n = sum(1 for _ in reader.iter_messages())
        stats = reader.get_summary().statistics
    assert stats is not None and n == stats.message_count == s.summary("rec_a")["written"]


def test_full_disk_gives_a_clear_error_and_a_readable_file(session):
    from mcap.reader import make_reader

    s = session
    log = s.log("rec_c")
    assert s.codes["rec_c"] == 1, log
    assert "file size limit reached" in log and "Traceback" not in log, log
    m = re.search(r"the file holds the (\d+) messages flushed before", log)
    assert m, log
    assert (s.tmp / "c.mcap").stat().st_size <= FSIZE_LIMIT
    with (s.tmp / "c.mcap").open("rb") as fh:  # linear read of the unfinished file (no summary)
        n = sum(1 for _ in make_reader(fh).iter_messages(log_time_order=False))
    assert n == int(m.group(1)) > 0
    summary = s.summary("rec_c")
    assert "file size limit" in summary["error"] and not summary["complete"]
    # every message received is in the file or counted as lost
    unwritten = summary["lost"] - sum(c["lost"] for c in summary["topics"].values())
    assert summary["written"] == n and summary["received"] == n + unwritten and unwritten > 0, summary


def test_second_testbed_in_the_same_domain_and_namespace_is_refused(session):
    s = session
    log_b = s.log("run_b")
    assert s.codes["run_b"] == 1 and s.codes["run_a_alive_after_b"] is None, log_b
    assert "start-up refused: another testbed runs in namespace '/'" in log_b, log_b
    refusal = log_b.split("start-up refused")[1]
    assert "testbed nodes in the graph: /" in refusal, log_b  # as discovered by then
    run_id = re.search(r"; run (\S+?);", s.log("run_a"))
    assert run_id and f"(run {run_id.group(1)};" in refusal, log_b  # the running one, by its run id
    # run A went on: every sample answered by its own controller (nothing of run B was configured)
    log_a = s.log("run_a")
    run_id = re.search(r"; run (\S+?);", log_a)
    assert run_id, log_a
    logs = s.tmp / "run_a" / "logs"
    plant = json.loads((logs / "structure_sim.summary.json").read_text())
    ctrl = json.loads((logs / "active_controller.summary.json").read_text())
    assert plant["run_id"] == ctrl["run_id"] == run_id.group(1)
    with np.load(logs / "structure_sim.record.npz") as record:  # the plant's own record names its run too
        assert str(record["run_id"]) == run_id.group(1)
    assert plant["commands"]["malformed"] == 0, plant
    assert plant["samples"] == N and plant["commands"]["accepted"] == ctrl["commands"], (plant, ctrl)
    # run B configured none of its nodes (nor, by name, run A's) before it was refused
    assert "hybrid-testbed: configured" not in log_b and "transition" not in log_b, log_b



def test_commands_of_another_run_are_ignored_and_counted(session):
    from hybrid_testbed.mcap_reader import read_messages

    s = session
    assert s.codes["foreign"] == 0 and f"published {FOREIGN}" in s.log("foreign"), s.log("foreign")
    logs = s.tmp / "run_a" / "logs"
    plant = json.loads((logs / "structure_sim.summary.json").read_text())
    assert plant["commands"]["foreign_run"] == FOREIGN, plant
    assert "command of another run ignored (frame_id 'foreign-run-1'" in (logs / "structure_sim.log").read_text()
    # none applied: the force the plant applied at every sample (its own record) is the command of its own run
    # answering that sample, as the hand-started recorder has them (frame_id = the run id); the foreign ones
    # (50 kN per story) are on the topic, in the recording, and nowhere in the plant's record
    run_id = plant["run_id"]
    cmds = [m.decoded for m in read_messages(s.tmp / "a.mcap", ["/actuators/command"]).messages]
    own = [c for c in cmds if c.header.frame_id == run_id]
    assert sum(c.header.frame_id == "foreign-run-1" for c in cmds) == FOREIGN and len(own) + FOREIGN == len(cmds)
    rec = np.load(s.tmp / "run_a" / "hybrid_run.npz")
    assert rec["q"].shape[0] == N and len(own) >= N - 1 - s.summary("rec_a")["topics"]["/actuators/command"]["lost"]
    k = np.array([round((c.header.stamp.sec + c.header.stamp.nanosec * 1e-9) * RATE) for c in own])
    commanded, applied = np.array([list(c.effort) for c in own]), rec["story_forces"][k]
    # equal, except zero force at the arming edge: before the plant's own arming gate opened (it is activated just
    # after the controller), the first armed commands are held at zero
    differ = np.flatnonzero(np.any(commanded != applied, axis=1))
    first_force = np.flatnonzero(np.any(applied != 0.0, axis=1))[0]
    assert np.all(applied[differ] == 0.0) and np.all(differ < first_force) and differ.size <= 5, differ
    assert np.max(np.abs(rec["story_forces"])) < 5.0e4


def test_hand_started_recorders_do_not_start_the_lockstep_run_before_it_is_armed(session):
    """Recorders A and C subscribe ``structure/sensors`` before the run (as many subscribers as the launcher waits
    for, with the controller's): the lock-step plant still starts only on the launcher's own start gate, opened once
    the nodes are armed, so the first sample is answered armed (no sample in shadow; ``start_gate``)."""
    s = session
    assert s.codes["run_a"] == 0, s.log("run_a")
    logs = s.tmp / "run_a" / "logs"
    plant = json.loads((logs / "structure_sim.summary.json").read_text())
    ctrl = json.loads((logs / "active_controller.summary.json").read_text())
    assert plant["arming"]["armed_at_sample"] == 0, plant["arming"]
    assert ctrl["armed_at_input"] == 0, ctrl
