"""Both plants give the same record for the same evaluation model and seed (issue 16).

``fake-daq --evaluation-model lab-5story-si-table --seed 7`` runs in lock-step against the test, which plays the
bridge on loopback UDP and answers every sensor frame with story forces computed from the measured signals in it
(a static feedback, so the sensor model's noise, bias, quantisation and dropouts reach the building).  The sim's
plant core (:class:`structure_sim.plant_loop.PlantLoop`, what ``structure-sim`` steps) runs the same evaluation
model and seed offline with the same feedback.  The measurements, the full-rate records and the evaluation model
they name must agree.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.contract import PLANT_EVALUATION_KEY
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.model import load_model
from ros_harness import NodeProcess, free_udp_ports, ros_env, udp_socket
from structure_sim.daq_channels import ChannelMap
from structure_sim.daq_codec import ACTUATOR_FRAME, NO_REF, SENSOR_FRAME, decode, encode
from structure_sim.ground_motion import make_ground_motion
from structure_sim.plant_loop import PlantLoop
from structure_sim.plant_record import load_evaluation

# may run beside another test (pytest.ini, marker parallel): lock-step against the test, exact records
pytestmark = pytest.mark.parallel

MODEL = load_model("lab-5story-si")
TABLE = "lab-5story-si-table"
RATE, DURATION, SEED = 500.0, 0.4, 7
N = int(round(RATE * DURATION)) + 1
#: Story forces (N) from the measured signals: a velocity feedback on the five velocity channels plus an offset.
GAIN = np.zeros((5, len(MODEL.sensors)))
for i, s in enumerate(MODEL.sensors):
    if s.quantity == "velocity":
        GAIN[min(s.floor - 1, 4), i] = -800.0
OFFSET = np.array([40.0, -20.0, 10.0, 0.0, 5.0])


def story_forces(y: np.ndarray) -> np.ndarray:
    return OFFSET + GAIN @ y


@pytest.mark.timeout(60)
def test_fake_daq_and_the_sim_core_give_the_same_record(tmp_path: Path, ros_domain: int) -> None:
    cmap = ChannelMap.default(MODEL)
    bridge = udp_socket(blocking=True)
    (daq_port,) = free_udp_ports(1)
    args = ["--model", MODEL.name, "--evaluation-model", TABLE, "--seed", str(SEED), "--sample-rate", str(RATE),
            "--ground-motion", "sine", "--sine-amplitude", "1.5", "--sine-frequency", "2.0", "--duration",
            str(DURATION), "--lockstep", "--lockstep-timeout", "2", "--exit-on-end", "--port", str(daq_port),
            "--bridge-port", str(bridge.getsockname()[1]), "--summary-file", str(tmp_path / "s.json"),
            "--record-file", str(tmp_path / "r.npz")]
    proc = NodeProcess("fake-daq", ros_env(tmp_path, ros_domain), tmp_path, args=args)
    dest = ("127.0.0.1", daq_port)
    measured = np.zeros((N, len(MODEL.sensors)))
    try:
        first, tx = None, 0
        end = time.monotonic() + 15.0
        bridge.settimeout(0.2)
        while first is None and time.monotonic() < end:  # keep-alives until the DAQ starts its record
            bridge.sendto(encode(ACTUATOR_FRAME, tx, 0.0, cmap.actuators_to_raw(np.zeros(5)), NO_REF), dest)
            tx += 1
            try:
                first = bridge.recv(65535)
            except TimeoutError:
                continue
        assert first is not None, "the fake DAQ never started"
        bridge.settimeout(10.0)
        for seen in range(N):
            frame = decode(first if seen == 0 else bridge.recv(65535))
            assert frame.type == SENSOR_FRAME and frame.seq == seen
            y = cmap.sensors_from_raw(frame.values).y
            measured[seen] = y
            bridge.sendto(encode(ACTUATOR_FRAME, tx, 0.0, cmap.actuators_to_raw(story_forces(y)), frame.seq), dest)
            tx += 1
        rc = proc.wait(20.0)
    finally:
        proc.stop()
        bridge.close()
    assert rc == 0, proc.output()

    # the sim's plant core with the same evaluation model, seed, ground motion and feedback
    _, a_k = make_ground_motion("sine", dt=1 / RATE, duration=DURATION, sine_amplitude=1.5, sine_frequency=2.0)
    loop = PlantLoop(MODEL, 1 / RATE, a_k, seed=SEED, evaluation=load_evaluation_model(TABLE))
    names = [a.name for a in MODEL.actuators]
    y_sim = np.zeros_like(measured)
    while not loop.done:
        k = loop.k
        _, y_sim[k], _ = loop.sample()
        assert loop.set_command(names, story_forces(y_sim[k]).tolist(), k) is None
        loop.advance()
    assert np.abs(measured).max() > 0 and np.isfinite(measured).all()
    np.testing.assert_allclose(measured, y_sim, rtol=1e-9, atol=1e-12)  # same noise, bias, quantisation, dropouts
    rec, ref = np.load(tmp_path / "r.npz"), loop.record.arrays()
    for field in ("t", "q", "qdot", "accel_abs", "a_g", "force", "command_index"):
        scale = max(np.abs(ref[field]).max(), 1e-300)
        np.testing.assert_allclose(rec[field], ref[field], rtol=1e-9, atol=1e-9 * scale, err_msg=field)
    # both name the evaluation model that ran, with the building it met
    ran = load_evaluation(tmp_path / "r.npz")
    assert ran == loop.record.evaluation and ran["evaluation_model"] == TABLE
    assert ran["building"]["factors"]["stiffness"] == [0.90, 0.92, 0.88, 0.95, 0.93]
    assert json.loads((tmp_path / "s.json").read_text())[PLANT_EVALUATION_KEY] == ran


@pytest.mark.parametrize("table, field", [("no-such-table", "evaluation model"),
                                          ("lab-5story-si-table", "design_model")])
def test_fake_daq_refuses_a_bad_evaluation_model(table: str, field: str, capsys: pytest.CaptureFixture) -> None:
    from structure_sim.fake_daq import main as fake_daq_main

    model = MODEL.name if table == "no-such-table" else "lu-skelton-5story"  # the lab table is lab-5story-si's
    rc = fake_daq_main(["--model", model, "--evaluation-model", table, "--ground-motion", "none", "--port", "0"])
    err = capsys.readouterr().err
    assert rc == 2 and field in err, err
