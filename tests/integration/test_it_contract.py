"""docs/topic_contract.md at topic level: the running plant and ``active-controller`` processes offer exactly the
contract's topics, types, QoS, names and frame ids, and the sensors come at about the configured rate.

Runs for both plants (tests/integration/conftest.py): ``structure-sim``, and ``fake-daq`` behind ``testbed-bridge``.
The plant's node name is not part of the contract (``structure_sim`` / ``testbed_bridge``: ``plant_node``)."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from hybrid_common.model import load_model
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from hybrid_common import contract

RATE = 200.0
PLANT = "<plant>"  # the plant's node name, from the plant_node fixture
CONTRACT = {  # topic: (type, publishing node)
    "/structure/sensors": ("sensor_msgs/msg/JointState", PLANT),
    "/structure/ground_acceleration": ("geometry_msgs/msg/AccelStamped", PLANT),
    "/structure/response": ("sensor_msgs/msg/JointState", PLANT),
    "/actuators/command": ("sensor_msgs/msg/JointState", "active_controller"),
    "/actuators/tendon_tension": ("sensor_msgs/msg/JointState", "active_controller"),
    "/controller/floor_forces": ("sensor_msgs/msg/JointState", "active_controller"),
    "/controller/status": ("diagnostic_msgs/msg/DiagnosticArray", "active_controller"),
}
SUBSCRIBED = {"/structure/sensors": "active_controller", "/actuators/command": PLANT}


def _ns(msg) -> int:  # noqa: ANN001
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.timeout(90)
def test_contract_topics_types_qos_names_and_rate(processes, observer, lab_active_design, plant_node):
    model = load_model("lab-5story-si")
    node = observer.node
    qos = QoSProfile(depth=1000)  # reliable + volatile as the contract; deep reader queue (loaded machine)
    types = {"sensor_msgs/msg/JointState": JointState, "geometry_msgs/msg/AccelStamped": AccelStamped,
             "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray}
    for topic, (typ, _) in CONTRACT.items():
        observer.subscribe(topic, types[typ], qos=qos)
    got = observer.messages
    sim = processes("structure-sim", {"design_file": str(lab_active_design), "sample_rate": RATE,
                                      "ground_motion": "el_centro", "pga_g": 0.05, "wait_for_subscribers": 2})
    ctrl = processes("active-controller", {"design_file": str(lab_active_design), "sample_rate": RATE})
    assert observer.spin_until(lambda: len(got["/structure/sensors"]) >= 10 and len(got["/actuators/command"]) >= 10,
                               40.0), sim.output() + ctrl.output()
    observer.spin_for(3.0)
    assert sim.alive() and ctrl.alive()

    # graph: names, types, publishing/subscribing nodes, QoS reliable + volatile
    names_types = dict(node.get_topic_names_and_types())
    for topic, (typ, pub_node) in CONTRACT.items():
        pub_node = plant_node if pub_node == PLANT else pub_node
        assert names_types.get(topic) == [typ], (topic, names_types.get(topic))
        infos = [i for i in node.get_publishers_info_by_topic(topic) if i.node_name == pub_node]
        assert len(infos) == 1, (topic, [i.node_name for i in node.get_publishers_info_by_topic(topic)])
        assert infos[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE, topic
        durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic.lstrip("/") in contract.HISTORY_TOPICS
                      else DurabilityPolicy.VOLATILE)  # the controller's status keeps its history
        assert infos[0].qos_profile.durability == durability, topic
    for topic, sub_node in SUBSCRIBED.items():
        sub_node = plant_node if sub_node == PLANT else sub_node
        assert sub_node in {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}, topic
    assert "/clock" not in names_types  # wall-clock mode: no /clock

    # content
    s = got["/structure/sensors"][-1]
    assert list(s.name) == model.sensor_names and len(s.position) == len(model.sensor_names)
    assert s.header.frame_id == "ground" and len(s.velocity) == 0 and len(s.effort) == 0
    r = got["/structure/response"][-1]
    floors = [f"floor_{i}" for i in range(1, 6)]
    assert list(r.name) == floors and len(r.position) == len(r.velocity) == len(r.effort) == 5
    g = got["/structure/ground_acceleration"][-1]
    assert g.header.frame_id == "ground" and np.isfinite(g.accel.linear.x)
    c = got["/actuators/command"][-1]
    assert list(c.name) == [a.name for a in model.actuators] and len(c.effort) == 5
    tt = got["/actuators/tendon_tension"][-1]
    assert list(tt.name) == [f"story_{i}.tendon_{ab}" for i in range(1, 6) for ab in "ab"]
    assert all(v >= 0 for v in tt.effort)
    u = got["/controller/floor_forces"][-1]
    assert list(u.name) == model.input_names and len(u.effort) == 5
    # one command per sensor sample, stamped with the sample's stamp; response and ground share the stamps
    sensor_stamps = {_ns(m) for m in got["/structure/sensors"]}
    cmd_stamps = [_ns(m) for m in got["/actuators/command"]]
    # any other command is a stale-sensor safe command (zero force, stamped with the controller's clock)
    others = [m for m in got["/actuators/command"] if _ns(m) not in sensor_stamps]
    assert all(not np.any(m.effort) for m in others), [list(m.effort) for m in others][:3]
    # (tolerant: on 2 shared cores a starved process can drop samples beyond the contract's keep-last depth,
    # contract.QOS_DEPTH = 100).  Counted from the
    # first answered sample on: on a loaded machine the observer's /actuators/command subscription can match seconds
    # after its /structure/sensors one (discovery), and the samples before that were answered unseen.
    first = min(set(cmd_stamps) & sensor_stamps)
    window = {t for t in sensor_stamps if t >= first}
    assert len(set(cmd_stamps) & window) >= 0.7 * len(window), (len(set(cmd_stamps) & window), len(window))
    assert {_ns(m) for m in got["/structure/ground_acceleration"]} <= sensor_stamps
    st = got["/controller/status"]
    assert 1 <= len(st) <= 6
    kv = {k.key: k.value for k in st[-1].status[0].values}
    assert kv["state"] == "running" and kv["design_id"], kv

    # rate: arrival rate and stamp spacing about 200 Hz (tolerant: 2 shared cores)
    arr = np.array([t for t, _ in observer.received["/structure/sensors"]])
    window = arr[arr > arr[-1] - 2.5]
    rate = (len(window) - 1) / (window[-1] - window[0])
    assert 0.7 * RATE < rate < 1.3 * RATE, rate
    stamps = np.sort(np.array(sorted(sensor_stamps), float) * 1e-9)
    assert abs(np.median(np.diff(stamps)) - 1 / RATE) < 0.3 / RATE
