"""The harness itself (:mod:`ros_harness`): domain claims, the stop escalation of :class:`NodeProcess`, and the
namespace of a :class:`TopicObserver` (a few seconds)."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest
from ros_harness import DomainClaim, NodeProcess, TopicObserver, claim_domain, ros_env
from std_msgs.msg import String


def test_domain_claims_are_distinct_and_locked() -> None:
    with claim_domain() as first, claim_domain() as second:
        assert first != second and 1 <= first <= 232 and 1 <= second <= 232
        with pytest.raises(RuntimeError, match="no free ROS domain"):  # held by the claim above
            DomainClaim(first, first)
    with DomainClaim(first, first) as again:  # released with the claim
        assert again == first


# a child that only reports SIGINT and SIGTERM (it never exits on its own)
_STUBBORN = """
import signal, time
def report(sig, _frame):
    print(f"got {sig}", flush=True)
signal.signal(signal.SIGINT, report)
signal.signal(signal.SIGTERM, report)
print("ready", flush=True)
while True:
    time.sleep(0.01)
"""


@pytest.mark.timeout(60)
def test_node_process_escalates_sigint_sigterm_sigkill(tmp_path: Path, ros_domain: int) -> None:
    proc = NodeProcess(sys.executable, ros_env(tmp_path, ros_domain), tmp_path, args=["-c", _STUBBORN],
                       name="stubborn")
    try:
        end = time.monotonic() + 20.0
        while "ready" not in proc.output() and proc.alive() and time.monotonic() < end:
            time.sleep(0.02)
        assert "ready" in proc.output(), proc.output()
        rc = proc.stop(timeout=0.5)
    finally:
        proc.kill()
    assert rc == -signal.SIGKILL, proc.output()
    got = [line for line in proc.output().splitlines() if line.startswith("got ")]
    assert got == [f"got {int(signal.SIGINT)}", f"got {int(signal.SIGTERM)}"], proc.output()


@pytest.mark.timeout(60)
def test_observer_namespace_sees_its_topic_only(ros_domain: int) -> None:
    with TopicObserver(ros_domain, "ns_observer", {"chatter": String}, namespace="/harness_ns") as inside, \
            TopicObserver(ros_domain, "root_observer", {"/chatter": String}) as outside:
        outside.publisher("/harness_ns/chatter", String)
        outside.publisher("/chatter", String)
        assert inside.wait_matched(20.0) and outside.wait_matched(20.0)

        def publish_both() -> None:
            outside.publish("/harness_ns/chatter", String(data="inside"))
            outside.publish("/chatter", String(data="outside"))

        end = time.monotonic() + 20.0
        while (inside.count("chatter") < 3 or outside.count("/chatter") < 3) and time.monotonic() < end:
            publish_both()
            inside.spin_for(0.02)
            outside.spin_for(0.02)
        inside.spin_for(0.2)
        assert inside.count("chatter") >= 3 and outside.count("/chatter") >= 3  # both topics carried messages
        assert {m.data for m in inside.messages["chatter"]} == {"inside"}
        assert {m.data for m in outside.messages["/chatter"]} == {"outside"}
