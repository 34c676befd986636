"""hybrid-testbed's config and child arguments without ROS: --namespace / --cpu-affinity, the node arguments
(namespace and /clock remap), the fake DAQ's, and the design written by the engine as a library."""

from __future__ import annotations

from pathlib import Path

import pytest
from hybrid_common.design_io import load_design
from hybrid_common.model import load_model
from hybrid_testbed.children import ros_argv
from hybrid_testbed.cli import build_parser
from hybrid_testbed.testbed_config import ConfigError, apply_overrides, check_namespace, load_config


def _cfg(*argv: str):  # noqa: ANN202
    args = build_parser().parse_args(["lab-5story-si", *argv])
    return apply_overrides(load_config(args.config), args)


def test_namespace_option_and_validation(tmp_path):
    assert _cfg().namespace == "" and _cfg("--namespace", "/lab1/").namespace == "lab1"
    assert _cfg("--namespace", "site_a/lab2").namespace == "site_a/lab2"
    for bad in ("1lab", "lab-1", "lab 1", "a//b"):
        with pytest.raises(ConfigError, match="--namespace"):
            _cfg("--namespace", bad)
    assert check_namespace("", "namespace") == ""
    path = tmp_path / "ns.yaml"
    path.write_text("model: lab-5story-si\nnamespace: lab3\ncpu_affinity: false\n")
    cfg = load_config(str(path))
    assert cfg.namespace == "lab3" and cfg.cpu_affinity is False
    path.write_text("model: lab-5story-si\ncpu_affinity: maybe\n")
    with pytest.raises(ConfigError, match="cpu_affinity"):
        load_config(str(path))


def test_cpu_affinity_option():
    assert _cfg().cpu_affinity is None  # automatic
    assert _cfg("--cpu-affinity").cpu_affinity is True and _cfg("--no-cpu-affinity").cpu_affinity is False


def test_ros_argv_namespace_and_clock_remap():
    assert ros_argv("x", {"a": 1.0, "b": "", "c": True}) == ["x", "--ros-args", "-p", "a:=1.0", "-p", "b:=''",
                                                            "-p", "c:=true"]
    args = ros_argv("x", {"a": 2}, "lab1")
    assert args[:6] == ["x", "--ros-args", "-r", "__ns:=/lab1", "-r", "/clock:=/lab1/clock"] and args[6:] == [
        "-p", "a:=2"]


@pytest.mark.timeout(120)
def test_design_written_by_the_engine_as_a_library(tmp_path):
    from hybrid_testbed.testbed_design import compute_design, write_design

    model = load_model("lab-5story-si")
    result = compute_design(model, "active", 5.0)
    out = tmp_path / "d" / "design.yaml"
    write_design(result, out)
    d = load_design(out)
    assert Path(out.with_name("design.params.yaml")).is_file()
    assert d.gamma1 == 5.0 and d.data["mode"] == "active" and d.controller.Ac.shape == result.controller.Ac.shape
    assert d.data["hinf_true"] <= 5.0
    assert d.data["margins"]["sample_rate"] == model.testbed_sample_rate  # as hybrid-design states them
    assert d.data["margins"]["stable_nominal"] and d.data["margins"]["delay_s"] > 0


def test_daq_key_file_option_only_checked_and_never_a_config_key(tmp_path):
    """``--daq-key-file``: the key checked at once (exit 2 naming the option), the path made absolute for the
    children; a config file cannot hold it (a secret does not travel with the config)."""
    assert _cfg().daq_key_file == ""
    (tmp_path / "daq.key").write_text("0123456789abcdef" * 2)
    assert _cfg("--daq-key-file", str(tmp_path / "daq.key")).daq_key_file == str((tmp_path / "daq.key").resolve())
    (tmp_path / "short.key").write_text("abc")
    for bad in ("short.key", "missing.key"):
        with pytest.raises(ConfigError, match="--daq-key-file"):
            _cfg("--daq-key-file", str(tmp_path / bad))
    path = tmp_path / "c.yaml"
    path.write_text(f"model: lab-5story-si\ndaq_key_file: {tmp_path / 'daq.key'}\n")
    with pytest.raises(ConfigError, match="daq_key_file"):
        load_config(str(path))
