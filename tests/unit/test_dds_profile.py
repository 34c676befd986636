"""The suite's Fast DDS profile (``hybrid_common.dds_profile``) and how the launcher's children get it."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hybrid_common.dds_profile import (
    PROFILE_ENV_VARS,
    apply_profile,
    configure_process,
    open_range_warning,
    profile_path,
)
from hybrid_testbed.children import child_env

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_shipped_profile_restricts_udp_to_loopback_and_disables_builtin_transports() -> None:
    root = ET.parse(profile_path()).getroot()
    kinds = {d.findtext("f:transport_id", namespaces=NS): d for d in root.iterfind(".//f:transport_descriptor", NS)}
    assert sorted(d.findtext("f:type", namespaces=NS) for d in kinds.values()) == ["SHM", "UDPv4"]
    udp = next(d for d in kinds.values() if d.findtext("f:type", namespaces=NS) == "UDPv4")
    assert [a.text for a in udp.iterfind("f:interfaceWhiteList/f:address", NS)] == ["127.0.0.1"]
    part = root.find(".//f:participant", NS)
    assert part is not None and part.get("is_default_profile") == "true"
    assert part.findtext("f:rtps/f:useBuiltinTransports", namespaces=NS) == "false"
    assert sorted(t.text for t in part.iterfind("f:rtps/f:userTransports/f:transport_id", NS)) == sorted(kinds)


@pytest.mark.parametrize("rng", ["LOCALHOST", "OFF"])
def test_loopback_ranges_name_the_profile(rng: str) -> None:
    env: dict[str, str] = {}
    assert apply_profile(env, rng.lower())
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == rng
    assert all(env[v] == str(profile_path()) for v in PROFILE_ENV_VARS)
    assert open_range_warning(rng) is None


@pytest.mark.parametrize("rng", ["SUBNET", "SYSTEM_DEFAULT"])
def test_open_ranges_drop_the_profile_and_warn(rng: str) -> None:
    env = {v: str(profile_path()) for v in PROFILE_ENV_VARS}  # e.g. inherited from scripts/env.sh
    assert not apply_profile(env, rng)
    assert not any(v in env for v in PROFILE_ENV_VARS) and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == rng
    warning = open_range_warning(rng)
    assert warning is not None and rng in warning and "every network interface" in warning


def test_operator_profile_is_kept(tmp_path: Path) -> None:
    own = tmp_path / "mine.xml"
    own.write_text("<dds/>")
    env = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(own)}
    assert not apply_profile(env, "LOCALHOST")
    assert env == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(own), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert configure_process(env) == "LOCALHOST"  # the middleware's own LOCALHOST mode with the operator's file


def test_node_process_hands_the_profile_to_the_middleware() -> None:
    env: dict[str, str] = {}
    assert configure_process(env) == "SYSTEM_DEFAULT"  # unset = LOCALHOST, with the profile
    assert all(env[v] == str(profile_path()) for v in PROFILE_ENV_VARS)
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert configure_process(env) == "SUBNET" and not any(v in env for v in PROFILE_ENV_VARS)


def test_launcher_children(monkeypatch: pytest.MonkeyPatch) -> None:
    for v in PROFILE_ENV_VARS:
        monkeypatch.delenv(v, raising=False)
    env = child_env("LOCALHOST")
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["PYTHONUNBUFFERED"] == "1"
    assert all(env[v] == str(profile_path()) for v in PROFILE_ENV_VARS)
    for v in PROFILE_ENV_VARS:
        monkeypatch.setenv(v, str(profile_path()))
    env = child_env("SUBNET")
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and not any(v in env for v in PROFILE_ENV_VARS)
