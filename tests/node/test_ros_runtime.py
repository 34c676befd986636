"""hybrid_common.ros_runtime: Fast DDS zombie shared-memory clean-up (not by nodes); run_node's exit codes, loop."""

from __future__ import annotations

import fcntl
import os
import secrets
import sys
from pathlib import Path

from hybrid_common.ros_runtime import clean_stale_shm

SHM = Path("/dev/shm")
TOOL = Path(sys.prefix) / "tools" / "fastdds" / "shm" / "clean.py"  # Fast DDS's own `fastdds shm clean`


def _segments() -> tuple[Path, Path]:
    """A zombie and a live Fast DDS segment: a file plus its "_el" lock file each (the owner holds a lock on the lock
    file while alive)."""
    assert SHM.is_dir() and TOOL.is_file(), "/dev/shm and Fast DDS's shm clean tool (installed with the ROS wheels)"
    zombie, live = (SHM / f"fastrtps_{secrets.token_hex(8)}" for _ in range(2))
    for seg in (zombie, live):
        seg.write_bytes(b"\0" * 16)
        Path(f"{seg}_el").write_bytes(b"")
    return zombie, live


def test_zombie_segment_removed_live_segment_kept():
    zombie, live = _segments()
    fd = os.open(f"{live}_el", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # what a live Fast DDS process holds
        assert clean_stale_shm({"HYBRID_SHM_CLEAN": "0"}) is None and zombie.exists(), "turned off, it cleaned"
        report = clean_stale_shm()
        assert report is not None and "zombie segments cleaned" in report
        assert not zombie.exists() and not Path(f"{zombie}_el").exists(), "the zombie segment was not removed"
        assert live.exists() and Path(f"{live}_el").exists(), "a live (locked) segment was removed"
    finally:
        os.close(fd)
        for f in (live, Path(f"{live}_el"), zombie, Path(f"{zombie}_el")):
            f.unlink(missing_ok=True)


def test_run_node_maps_errors_to_codes_and_calls_between_spins(ros_domain: int, monkeypatch, capsys) -> None:
    """The exit code of a start-up error comes from its type (first match of ``error_codes``); ``between_spins``
    runs outside the callbacks with the one executor, until ``done``."""
    from hybrid_common.ros_runtime import run_node
    from rclpy.node import Node

    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))

    class Infeasible(RuntimeError):
        pass

    def failing() -> Node:
        raise Infeasible("gamma1 cannot be met")

    codes = (((Infeasible,), 3), ((RuntimeError,), 4))
    assert run_node(failing, "probe", [], error_codes=codes) == 3
    assert "probe: gamma1 cannot be met" in capsys.readouterr().err
    assert run_node(failing, "probe", [], error_codes=codes[1:]) == 4
    executors: list[object] = []
    monkeypatch.delenv("HYBRID_SHM_CLEAN", raising=False)
    zombie, live = _segments()
    try:
        code = run_node(lambda: Node("run_node_probe"), "probe", [], done=lambda _: len(executors) >= 3,
                        between_spins=lambda node, executor: executors.append(executor))
        # a node never cleans Fast DDS's shared memory (it would race with a participant starting beside it)
        assert zombie.exists() and Path(f"{zombie}_el").exists(), "a node cleaned the shared memory"
    finally:
        for f in (live, Path(f"{live}_el"), zombie, Path(f"{zombie}_el")):
            f.unlink(missing_ok=True)
    assert code == 0 and len(executors) == 3 and len({id(e) for e in executors}) == 1
