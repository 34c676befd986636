"""The plant side's monitoring messages (``docs/topic_contract.md``), built once for the sim and the bridge."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import AccelStamped
from sensor_msgs.msg import JointState

#: ``header.frame_id`` of every plant-side message.
FRAME_ID = "ground"


def ground_message(sec: int, nanosec: int, ground_acceleration: float) -> AccelStamped:
    """``structure/ground_acceleration``: ``accel.linear.x`` = ``a_g`` (model units, m/s^2 for SI)."""
    g = AccelStamped()
    g.header.stamp.sec, g.header.stamp.nanosec = sec, nanosec
    g.header.frame_id = FRAME_ID
    g.accel.linear.x = float(ground_acceleration)
    return g


def response_message(sec: int, nanosec: int, floor_names: Sequence[str], q: np.ndarray, qdot: np.ndarray,
                     abs_acc: np.ndarray) -> JointState:
    """``structure/response``: floor displacement and velocity relative to the ground (m, m/s) and absolute
    floor acceleration (m/s^2), one entry per floor."""
    r = JointState()
    r.header.stamp.sec, r.header.stamp.nanosec = sec, nanosec
    r.header.frame_id = FRAME_ID
    r.name = list(floor_names)
    r.position, r.velocity, r.effort = q.tolist(), qdot.tolist(), abs_acc.tolist()
    return r
