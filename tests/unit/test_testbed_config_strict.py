"""Strict testbed configs: an unknown key names its place and the nearest valid key, a wrong type
or range names the field and the range, a model file given as a config is refused with the ``model:`` hint -- in
:func:`load_config` and through the real ``hybrid-testbed`` console script (exit 2); docs/config.md documents every
key of :class:`TestbedConfig` and no other, and its examples are the shipped built-in configs."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest
import yaml
from hybrid_testbed.testbed_config import (
    CONFIG_KEYS,
    DESIGN_KEYS,
    FIELD_KEYS,
    GROUND_MOTION_KEYS,
    PRETEST_KEYS,
    ConfigError,
    builtin_configs,
    load_config,
)
from hybrid_testbed.testbed_config import TestbedConfig as Config

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "config.md"
MODEL_FILE = ROOT / "src" / "hybrid_common" / "hybrid_common" / "data" / "models" / "lab-5story-si.yaml"
EXE = str(Path(sys.executable).with_name("hybrid-testbed"))

# (config text, the message it must give)
BAD = [
    ("model: lab-5story-si\nsample_rat: 1000\n", "sample_rat: unknown key; did you mean sample_rate?"),
    ("model: lab-5story-si\nlockstepp: false\n", "lockstepp: unknown key; did you mean lockstep?"),
    ("ground_motion: {kind: sine, duraton: 2}\n", "ground_motion.duraton: unknown key; did you mean duration?"),
    ("design: {mode: active, gama1: 3}\n", "design.gama1: unknown key; did you mean gamma1?"),
    ("zzz: 1\n", "zzz: unknown key; allowed keys: name, model, design"),
    ("lockstep: 'no'\n", "lockstep: expected true or false, got 'no'"),
    ("sample_rate: -5\n", "sample_rate: must be a finite number > 0, got -5"),
    ("sample_rate: true\n", "sample_rate: expected a number, got True"),
    ("sample_rate: 1000000\n", "sample_rate: must be in [0.01, 100000] Hz (the plant's and the controller's "
                               "range), got 1e+06"),
    ("run_timeout: -1\n", "run_timeout: must be a finite number >= 0, got -1"),
    ("realtime_priority: 120\n", "realtime_priority: must be an integer in [0, 99], got 120"),
    ("ground_motion: {seed: 1.5}\n", "ground_motion.seed: must be an integer >= 0, got 1.5"),
    ("ground_motion: {time_scale: 0}\n", "ground_motion.time_scale: must be a finite number > 0"),
    ("ground_motion: {pga: 1, pga_g: 0.1}\n", "ground_motion: give pga or pga_g, not both"),
    ("ground_motion: {kind: 3}\n", "ground_motion.kind: expected a non-empty string, got 3"),
    ("design: {mode: hybird}\n",
     "design.mode: must be one of ['active', 'passive', 'hybrid', 'identification'], got 'hybird'"),
    ("discretisation: euler\n", "discretisation: must be zoh or tustin"),
    ("plant: rig\n", "plant: must be sim, bridge or daq"),
    ("plant: daq\ndaq_host: 192.168.1.20\n", "daq_host: '192.168.1.20' is not a loopback address; a DAQ on the "
                                             "network needs allow_remote: true"),
    ("daq_port: 0\n", "daq_port: must be an integer in [1, 65535], got 0"),
    ("pretest: {tare_ss: 1}\n", "pretest.tare_ss: unknown key; did you mean tare_s?"),
    ("pretest: {tare_s: 0}\n", "pretest.tare_s: must be a finite number > 0"),
    ("allow_remote: 1\n", "allow_remote: expected true or false, got 1"),
    ("model: 5\n", "model: expected a non-empty string, got 5"),
    ("- sample_rate\n", "expected a mapping of the keys of docs/config.md"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[m.split(":")[0] for _t, m in BAD])
def test_load_config_refuses_naming_the_place(tmp_path, text, message):
    path = tmp_path / "lab.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(str(path))
    assert str(info.value).startswith(f"config {path}: ") and message in str(info.value), str(info.value)


def test_model_file_given_as_config_is_refused_with_the_model_hint():
    with pytest.raises(ConfigError) as info:
        load_config(str(MODEL_FILE))
    msg = str(info.value)
    assert "building model file" in msg and f"model: {MODEL_FILE}" in msg and "--model" in msg, msg


def test_valid_config_with_every_key_loads(tmp_path):
    (tmp_path / "quake.csv").write_text("0, 0\n1, 1\n")
    (tmp_path / "table.yaml").write_text("name: table\ndesign_model: lab-5story-si\ndelay: 1.0e-3\n")
    path = tmp_path / "full.yaml"
    path.write_text(yaml.safe_dump({
        "name": "full", "model": "lab-5story-si", "design": {"mode": "active", "gamma1": 4},
        "ground_motion": {"kind": "file", "component": "hor1", "pga": 1.5, "time_scale": 1.0, "duration": 1.0,
                          "seed": 3, "file": "quake.csv", "file_units": "g"},
        "sample_rate": 200, "lockstep": False, "lockstep_timeout": 1.0, "real_time_factor": 1.0,
        "discretisation": "tustin", "startup_timeout": 30, "run_timeout": 0, "plant": "bridge",
        "record": "run.mcap", "namespace": "lab1", "cpu_affinity": None, "monitor_rate": 0,
        "realtime_priority": 10, "composition": True, "daq_host": "::1", "daq_port": 40001,
        "listen_host": "localhost", "listen_port": 40002, "channel_map": "", "allow_remote": False,
        "daq_end_gap": 1.5, "pretest": {"check_s": 2, "tare_s": 0.5, "tare_limit_position": 0.01,
                                         "tare_limit_velocity": 0.1, "tare_limit_acceleration": 1.0},
        "evaluation_model": "table.yaml", "arm": "manual", "passive": "emulated", "live": "0.0.0.0:9100",
        "live_page": 9200}))
    cfg = load_config(str(path))
    assert set(yaml.safe_load(path.read_text())) == set(CONFIG_KEYS)
    assert cfg.design_mode == "active" and cfg.gamma1 == 4.0 and cfg.sample_rate == 200.0 and not cfg.lockstep
    assert cfg.ground_motion["file"] == str(tmp_path / "quake.csv") and cfg.record == str(tmp_path / "run.mcap")
    assert cfg.realtime_priority == 10 and cfg.effective_realtime_priority() == 10 and cfg.composition is True
    assert cfg.arm == "manual" and cfg.passive == "emulated" and (cfg.live, cfg.live_page) == ("0.0.0.0:9100", 9200)
    assert (cfg.daq_host, cfg.daq_port, cfg.listen_host, cfg.listen_port) == ("::1", 40001, "localhost", 40002)
    assert cfg.daq_end_gap == 1.5 and (cfg.check_s, cfg.tare_s, cfg.tare_limit_velocity) == (2.0, 0.5, 0.1)
    assert cfg.evaluation_model == str(tmp_path / "table.yaml")  # relative to the config, like the model


def test_evaluation_model_key_is_checked(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("model: lab-5story-si\nevaluation_model: no-such-table\n")
    with pytest.raises(ConfigError, match="evaluation_model"):
        load_config(str(path))
    (tmp_path / "bad.yaml").write_text("name: bad\ndelay: -1\n")
    path.write_text("model: lab-5story-si\nevaluation_model: bad.yaml\n")
    with pytest.raises(ConfigError, match="evaluation_model: delay"):
        load_config(str(path))
    assert load_config("lab-5story-si").evaluation_model == ""


def test_daq_mode_is_free_running_and_a_remote_daq_needs_allow_remote(tmp_path):
    path = tmp_path / "lab.yaml"
    path.write_text("model: lab-5story-si\nplant: daq\nlockstep: true\ndaq_host: 192.168.1.20\n"
                    "listen_host: 192.168.1.10\nallow_remote: true\n")
    cfg = load_config(str(path))
    assert cfg.plant == "daq" and not cfg.lockstep and cfg.effective_composition() and cfg.allow_remote

def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([EXE, *args], env=dict(os.environ), capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)


@pytest.mark.timeout(90)
def test_console_script_exits_2_naming_the_key(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("model: lab-5story-si\nlockstepp: false\n")
    r = _run([str(path), "--quiet"])
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert f"invalid input: config {path}: lockstepp: unknown key; did you mean lockstep?" in r.stderr, r.stderr
    r = _run([str(MODEL_FILE), "--quiet"])
    assert r.returncode == 2 and "building model file" in r.stderr and f"model: {MODEL_FILE}" in r.stderr, r.stderr


def test_sample_rate_range_is_the_nodes_own():
    """The launcher's range is the plant's and the controller's parameter ranges, intersected (read independently
    from their tables here)."""
    from active_controller.parameters import CONTROLLER_PARAMETERS
    from hybrid_testbed.testbed_config import sample_rate_range
    from structure_sim.parameters import SIM_PARAMETERS

    (sim,) = [p for p in SIM_PARAMETERS if p.name == "sample_rate"]
    (ctrl,) = [p for p in CONTROLLER_PARAMETERS if p.name == "sample_rate"]
    assert sample_rate_range() == (max(sim.low, ctrl.low), min(sim.high, ctrl.high)) == (0.01, 1e5)


def test_binary_config_is_a_config_error(tmp_path):
    path = tmp_path / "photo.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    with pytest.raises(ConfigError, match=r"^config: .*photo.yaml' is not a text file"):
        load_config(str(path))


@pytest.mark.timeout(120)
def test_console_script_exits_2_for_binary_inputs_and_an_impossible_rate(tmp_path):
    """A binary config, model or design file and a 1e6 Hz rate: exit 2 with the field named, before any design is
    computed or any node started (issue 18: they gave exit 4, or failed only once the nodes refused the rate)."""
    blob = tmp_path / "photo.yaml"
    blob.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    for args, needle in (([str(blob)], "is not a text file"),
                         (["lab-5story-si", "--model", str(blob)], "is not a text file"),
                         (["lab-5story-si", "--design", str(blob)], "is not a text file"),
                         (["lab-5story-si", "--sample-rate", "1e6"], "sample_rate: must be in [0.01, 100000] Hz")):
        r = _run([*args, "--out", str(tmp_path / "out")])
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        assert "invalid input: " in r.stderr and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert "started" not in r.stderr and "design" not in r.stdout, r.stderr  # nothing ran


# -- docs/config.md --------------------------------------------------------------------------------------------

def _documented_keys() -> list[str]:
    keys = []
    in_table = False
    for line in DOC.read_text().splitlines():
        if line.startswith("| key |"):
            in_table = True
            continue
        if in_table and not line.startswith("|"):
            break
        m = re.match(r"\| `([a-z_.0-9]+)` \|", line)
        if in_table and m:
            keys.append(m.group(1))
    return keys


def test_every_field_of_testbed_config_is_documented_and_nothing_else():
    documented = _documented_keys()
    assert len(documented) == len(set(documented)), "a key documented twice"
    fields = {f.name for f in dataclasses.fields(Config)}
    assert set(FIELD_KEYS) == fields  # each field says which key it comes from (or none: set by the loader)
    from_fields = {k for k in FIELD_KEYS.values() if k is not None}
    schema = ({*CONFIG_KEYS} | {f"design.{k}" for k in DESIGN_KEYS}
              | {f"ground_motion.{k}" for k in GROUND_MOTION_KEYS} | {f"pretest.{k}" for k in PRETEST_KEYS})
    assert from_fields <= schema
    assert set(documented) == schema | from_fields, (set(documented) ^ (schema | from_fields))
    assert {k.split(".")[0] for k in from_fields} == set(CONFIG_KEYS)  # every top-level key feeds a field


def test_doc_examples_are_the_builtin_configs():
    blocks = re.findall(r"```yaml\n(.*?)```", DOC.read_text(), flags=re.S)
    examples = {d["name"]: d for d in map(yaml.safe_load, blocks)}
    assert set(examples) == set(builtin_configs())
    for name in builtin_configs():
        shipped = yaml.safe_load((resources.files("hybrid_testbed") / "data" / "testbed" / f"{name}.yaml").read_text())
        assert examples[name] == shipped, name
        load_config(name)
