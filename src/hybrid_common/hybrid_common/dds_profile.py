"""The suite's Fast DDS profile: DDS on loopback and shared memory only (ROS-free; environment variables and a path).

``data/dds/loopback_only.xml`` (package data, :func:`profile_path`) is the default participant profile of every
process the suite starts: the UDPv4 transport is restricted to ``127.0.0.1`` (every socket, receiving and
sending, is bound to loopback; discovery multicast is joined on ``lo`` only) plus the shared-memory transport;
the built-in transports are off.  A probe that reaches the machine only through a network address finds no DDS
socket to talk to.

* :func:`apply_profile` puts it into an environment (``FASTRTPS_DEFAULT_PROFILES_FILE`` for Fast DDS 2.x, as in
  ROS 2 Jazzy, and ``FASTDDS_DEFAULT_PROFILES_FILE`` for 3.x) for a discovery range of :data:`LOOPBACK_RANGES`;
  for ``SUBNET`` / ``SYSTEM_DEFAULT`` (a real multi-host testbed) it takes it out again.  An operator's own
  profile (either variable naming another file) is never replaced.
* :func:`configure_process` runs in every node process before ``rclpy.init``
  (:func:`hybrid_common.ros_runtime.run_nodes`): the range defaults to ``LOCALHOST`` and the profile is applied.
  With ``LOCALHOST`` and this profile in force it hands the profile to the middleware as it is
  (``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` inside the process): in ``LOCALHOST`` mode rmw_fastrtps 8.4
  (Jazzy) adds a UDPv4 transport of its own without an interface restriction, whose sending sockets are bound
  to every interface.  The profile confines discovery to this host by itself.
"""

from __future__ import annotations

from collections.abc import MutableMapping
from importlib import resources
from pathlib import Path

#: the environment variables naming Fast DDS's default XML profiles file (2.x, 3.x)
PROFILE_ENV_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: discovery ranges under which the suite's processes use the loopback-only profile
LOOPBACK_RANGES = ("LOCALHOST", "OFF")
#: discovery ranges that open DDS to the network (the profile is not used; the launcher warns)
OPEN_RANGES = ("SUBNET", "SYSTEM_DEFAULT")
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: what the range of a process is when nothing says otherwise
DEFAULT_RANGE = "LOCALHOST"


def profile_path() -> Path:
    """Absolute path of the shipped profile (``hybrid_common/data/dds/loopback_only.xml``)."""
    return Path(str(resources.files("hybrid_common").joinpath("data", "dds", "loopback_only.xml"))).resolve()


def _is_ours(value: str | None) -> bool:
    if not value:
        return False
    try:
        return Path(value).resolve() == profile_path()
    except OSError:
        return False


def own_profile(env: MutableMapping[str, str]) -> str | None:
    """The operator's own profile file named in ``env`` (a variable of :data:`PROFILE_ENV_VARS` naming another
    file than the suite's), else ``None``."""
    return next((env[v] for v in PROFILE_ENV_VARS if env.get(v) and not _is_ours(env[v])), None)


def apply_profile(env: MutableMapping[str, str], discovery_range: str) -> bool:
    """Set ``ROS_AUTOMATIC_DISCOVERY_RANGE`` in ``env`` to ``discovery_range`` and, for :data:`LOOPBACK_RANGES`,
    name the suite's profile in both :data:`PROFILE_ENV_VARS` (for other ranges remove it from them).  An
    operator's own profile (:func:`own_profile`) is left as it is.  Returns whether the suite's profile is in
    force in ``env`` afterwards."""
    rng = str(discovery_range).upper()
    env[RANGE_ENV] = rng
    if own_profile(env) is not None:
        return False
    path = str(profile_path())
    for var in PROFILE_ENV_VARS:
        if rng in LOOPBACK_RANGES:
            env[var] = path
        else:
            env.pop(var, None)
    return rng in LOOPBACK_RANGES


def configure_process(env: MutableMapping[str, str]) -> str:
    """Before ``rclpy.init`` in a node process: range ``LOCALHOST`` unless ``env`` sets one, the profile applied
    (:func:`apply_profile`); with ``LOCALHOST`` and the suite's profile in force the middleware gets the profile
    as it is (range ``SYSTEM_DEFAULT``, see the module text).  Returns the range the middleware is given."""
    rng = (env.get(RANGE_ENV) or DEFAULT_RANGE).upper()
    if apply_profile(env, rng) and rng == "LOCALHOST":
        env[RANGE_ENV] = "SYSTEM_DEFAULT"
    return env[RANGE_ENV]


def open_range_warning(discovery_range: str) -> str | None:
    """The warning for a range of :data:`OPEN_RANGES` (``None`` for the others)."""
    rng = str(discovery_range).upper()
    if rng not in OPEN_RANGES:
        return None
    return (f"warning: --discovery-range {rng}: DDS discovers and listens on every network interface of this "
            "machine, without the loopback-only profile and without authentication: any host on the network can "
            "see the nodes, read the topics and set parameters (README, 'Network exposure')")
