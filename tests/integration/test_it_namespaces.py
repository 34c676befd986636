"""``hybrid-testbed --namespace NS``: two testbeds side by side in two namespaces of ONE ROS domain.

Both run the same short lock-step El Centro run of ``lab-5story-si`` at the same time.  If one saw the other's
topics (sensors, commands, ``/clock``) the recorded runs would hold twice the samples, mixed commands or a disturbed
trajectory.  Each must complete on its own: every sample once, one command per sample of its own plant, and the
trajectory of the sampled closed loop computed offline (hybrid_testbed.eval_simulation, no ROS involved), identical in
both namespaces.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.cdr import decode_joint_state
from hybrid_common.design_io import load_design
from hybrid_testbed.eval_simulation import simulate_closed_loop
from hybrid_testbed.mcap_reader import read_messages

# may run beside another test (pytest.ini, marker parallel): two lock-step launcher runs against the offline loop
pytestmark = pytest.mark.parallel

EXE = str(Path(sys.executable).with_name("hybrid-testbed"))
RATE, DURATION, PGA_G = 200.0, 2.0, 0.15
TOL = 1e-9  # relative to the peak: the lock-step run is the sampled closed loop (float64 through CDR)


def _start(tmp_path: Path, env: dict[str, str], design: Path, ns: str, record: bool) -> subprocess.Popen:
    cmd = [EXE, "lab-5story-si", "--design", str(design), "--duration", str(DURATION), "--sample-rate", str(RATE),
           "--pga-g", str(PGA_G), "--namespace", ns, "--json", "--out", str(tmp_path / ns)]
    if record:  # hybrid-record in the namespace too
        cmd += ["--record", str(tmp_path / f"{ns}.mcap")]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


@pytest.mark.timeout(300)
def test_two_testbeds_in_two_namespaces_do_not_cross(tmp_path, ros_env, lab_active_design):
    procs = {ns: _start(tmp_path, ros_env, lab_active_design, ns, ns == "lab2") for ns in ("lab1", "lab2")}
    outs: dict[str, tuple[str, str]] = {}
    try:
        for ns, proc in procs.items():
            outs[ns] = proc.communicate(timeout=240)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    n = int(DURATION * RATE) + 1
    recs = {}
    for ns, proc in procs.items():
        stdout, stderr = outs[ns]
        assert proc.returncode == 0, (ns, stderr)
        assert f"namespace /{ns}" in stderr, stderr
        run = json.loads(stdout)["run"]
        assert run["complete"] and run["recorded_samples"] == n, (ns, run)
        assert not any(run["missing"].values()), (ns, run)
        # the controller answered each sample of its own plant exactly once, nothing from the other testbed
        assert run["sim_samples"] == n and run["commands_accepted"] == n, (ns, run)
        assert run["lockstep_timeouts"] == 0 and run["commands_malformed"] == 0, (ns, run)
        recs[ns] = np.load(tmp_path / ns / "hybrid_run.npz")

    d = load_design(lab_active_design)
    ag = recs["lab1"]["ground_accel"]
    ref = simulate_closed_loop(d.model, d.p, d.controller, ag, 1.0 / RATE)
    for key, ref_key in (("q", "q"), ("qdot", "qdot"), ("floor_forces", "u"), ("story_forces", "s")):
        peak = np.max(np.abs(getattr(ref, ref_key)))
        assert peak > 0, key
        for ns, rec in recs.items():
            err = np.max(np.abs(rec[key] - getattr(ref, ref_key)))
            assert err <= TOL * peak, f"{ns} {key}: max error {err:.3g} vs peak {peak:.3g}"
    np.testing.assert_array_equal(recs["lab1"]["q"], recs["lab2"]["q"])
    np.testing.assert_array_equal(recs["lab1"]["t"], recs["lab2"]["t"])
    # lab2's recorder recorded lab2's topics only, every sensor sample and command (once, but for sample 0)
    mcap = read_messages(tmp_path / "lab2.mcap")
    topics = {m.topic for m in mcap.messages}
    assert mcap.complete and {t.split("/")[1] for t in topics} == {"lab2"}, topics
    for topic in ("/lab2/structure/sensors", "/lab2/actuators/command"):
        msgs = mcap.topic(topic)
        stamps = [(d.sec, d.nanosec) for d in (decode_joint_state(m.data) for m in msgs)]
        assert len(set(stamps)) == n, (topic, len(stamps), len(set(stamps)))
        # beyond one per sample, only the lock-step start handshake's copies of sample 0 (and the answers to them):
        # the very same message again
        copies = [m.data for m, st in zip(msgs, stamps) if st == (0, 0)]
        assert len(msgs) == n - 1 + len(copies) and all(c == copies[0] for c in copies), (topic, len(copies))
