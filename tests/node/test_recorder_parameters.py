"""``hybrid_record`` declares exactly RECORDER_PARAMETERS with the table's descriptors; bad values exit 2 naming
the parameter; a fresh recording is a valid (empty) MCAP for the standard reader before the first message."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import rclpy
from ros_harness import ros_env

RCLPY_OWN = {"use_sim_time", "start_type_description_service"}  # every rclpy node declares these


@pytest.mark.timeout(60)
def test_declared_parameters_are_the_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          ros_domain: int) -> None:
    from hybrid_testbed.parameters import RECORDER_PARAMETERS
    from hybrid_testbed.recorder_node import make_node
    from mcap.reader import make_reader

    monkeypatch.chdir(tmp_path)  # output '' -> hybrid_record_<UTC time>.mcap here
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    rclpy.init(args=["hybrid-record", "--ros-args", "-p", "flush_every:=5"], domain_id=ros_domain)
    node = None
    try:
        node = make_node()
        assert set(node.list_parameters([], 0).names) - RCLPY_OWN == {p.name for p in RECORDER_PARAMETERS}
        for row in RECORDER_PARAMETERS:
            desc = node.describe_parameter(row.name)
            assert row.description in desc.description and desc.read_only, row.name
            if row.kind == "int":
                (rng,) = desc.integer_range
                assert (rng.from_value, rng.to_value) == (row.low, row.high), row.name
        assert node.get_parameter("flush_every").value == 5 and node.recorder.flush_every == 5
        (path,) = tmp_path.glob("hybrid_record_*.mcap")
        with path.open("rb") as fh:  # nothing recorded yet: still a valid file
            reader = make_reader(fh)
            assert reader.get_header().profile == "ros2"
            assert list(reader.iter_messages()) == []
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("param", ["flush_every:=0", "flush_interval:=-1.0", "time_source:=bogus",
                                   "queue_depth:=0", "topics:=['structure/sensors', 'structure/sensors']"])
def test_bad_parameter_exits_2_naming_it(tmp_path: Path, param: str, ros_domain: int) -> None:
    r = subprocess.run(["hybrid-record", "--ros-args", "-p", f"output:={tmp_path / 'x.mcap'}", "-p", param],
                       env=ros_env(tmp_path, ros_domain), cwd=tmp_path, capture_output=True, text=True, timeout=40)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert param.split(":=")[0] in r.stderr and "Traceback" not in r.stderr, r.stderr
