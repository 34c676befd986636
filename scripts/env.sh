# Sourced by the project's scripts: the project's ROS environment defaults.
# Loopback-only discovery unless the caller opened it (a real multi-host testbed may set SUBNET).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# DDS on loopback and shared memory only: the suite's Fast DDS profile (package data of hybrid_common, the file
# hybrid_common.dds_profile.profile_path() names; the nodes apply it themselves too), unless the caller opened
# discovery (SUBNET / SYSTEM_DEFAULT) or named a profile of their own.
case "$ROS_AUTOMATIC_DISCOVERY_RANGE" in
  LOCALHOST|OFF)
    _profile="$_root/src/hybrid_common/hybrid_common/data/dds/loopback_only.xml"
    export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_profile}"
    export FASTDDS_DEFAULT_PROFILES_FILE="${FASTDDS_DEFAULT_PROFILES_FILE:-$_profile}"
    unset _profile ;;
esac
# The project's console scripts first on PATH (as after `source .venv/bin/activate`).
case ":$PATH:" in *":$_root/.venv/bin:"*) ;; *) export PATH="$_root/.venv/bin:$PATH" ;; esac
unset _root
