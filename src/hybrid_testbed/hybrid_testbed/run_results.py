"""What a finished testbed run yields: the facts of its summary files and the hybrid run of its full-rate record.

Functions of a :class:`hybrid_testbed.run.TestbedRun` after its children stopped (they read the files the children
wrote, never their logs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hybrid_common import contract

from . import facts as run_facts
from . import testbed_summary as tsum

if TYPE_CHECKING:
    from .run import TestbedRun

NODE_BRIDGE, NODE_CTRL, NODE_SIM = contract.NODE_BRIDGE, contract.NODE_CONTROLLER, contract.NODE_SIM


def collect_facts(run: TestbedRun) -> dict[str, Any]:
    """The plant's counters (samples, lock-step timeouts, commands, watchdog) from its summary file(s),
    ``realtime`` (plant side, plus the controller's latency and CPU from its summary file)."""
    src = run_facts.read_json(run.out_file(run.plant_source, "summary"))
    if src is None and not run.interrupted and run.t_run is not None:
        run.failures.append(f"{run.plant_source} wrote no summary file "
                             f"{run.out_file(run.plant_source, 'summary')}")
    bridge = run_facts.read_json(run.out_file(NODE_BRIDGE, "summary")) if run.bridge_mode else None
    if run.daq_mode:
        out = run_facts.daq_facts(bridge)
        run.pretest = run.pretest or run_facts.pretest_facts(bridge)
    elif run.bridge_mode:
        out = run_facts.bridge_facts(src, bridge)
    else:
        out = run_facts.sim_facts(src)
    # the control PC's accounting from its record (host-late, DAQ-late), but in lock-step: there the DAQ waits
    # for each answer, so the accounting is the fake DAQ's (no deadline, every command on time or a timeout)
    rt = (run_facts.realtime_facts(bridge, contract.REALTIME_KEYS + contract.CONTROL_REALTIME_KEYS)
          if run.bridge_mode and not run.cfg.lockstep else run_facts.realtime_facts(src))
    ctrl = run_facts.read_json(run.out_file(NODE_CTRL, "summary"))
    rt.update(run_facts.controller_facts(ctrl))
    out["arming"] = run_facts.arming_facts(bridge if run.bridge_mode else src, ctrl)
    out["passive_emulation"] = (ctrl or {}).get("passive_emulation")
    out["realtime"] = rt
    out["composition"] = run.composed
    out["evaluation_model"] = run_facts.evaluation_facts(src)
    out[contract.RUN_ID_KEY] = run.run_id
    return out


def recorded_run(run: TestbedRun) -> tsum.RecordedRun:
    """The hybrid run from the full-rate record of the run's ``record_source``: the sim's (``u`` from the observer
    where received), or with the bridge (bridge and DAQ mode) the run phase of the control PC's record."""
    m, obs = run.design.model, run.observer
    floors, path = [f"floor_{i}" for i in range(1, m.n_floors + 1)], run.out_file(run.record_source, "record")
    rec = tsum.load_control_record(path) if run.bridge_mode else tsum.load_plant_record(path)
    if rec is None:  # none written: an empty run (the report says the record is missing)
        return tsum.run_from_plant_record(tsum.empty_plant_record(m.n_floors, len(m.actuators)), 0 if
                                          run.bridge_mode else run.n_samples, {}, len(m.control_floors),
                                          floors, [a.name for a in m.actuators], m.input_names)
    if run.bridge_mode:
        out = tsum.run_from_control_record(rec, floors, m.input_names, 0 if run.daq_mode else run.n_samples)
        if obs is not None and run.clock_is_daqs:  # u where its stamp is the DAQ's sample time
            tsum.fill_floor_forces(out, obs.floor_forces)
    else:
        out = tsum.run_from_plant_record(rec, run.n_samples, obs.floor_forces if obs else {},
                                         len(m.control_floors), floors, [a.name for a in m.actuators],
                                         (obs.input_names if obs else []) or m.input_names)
    out.record_file = str(path)
    return out
