"""Parameter tables of the plant-side nodes (``structure_sim``, ``testbed_bridge``): one row per parameter.

Each node declares its table with :func:`hybrid_common.params.declare_table` (ranges in the descriptor, start-up
validation) and checks the dynamic rows in its on-set callback with :func:`hybrid_common.params.check`.  The
per-device ``p.<device>`` parameters of the simulator are not in the table: their names and boxes come from the
model (declared separately, box-checked).  Units are the model's (SI: m, N, s) unless a row says otherwise.
"""

from __future__ import annotations

from hybrid_common.constants import (
    DEFAULT_BRIDGE_PORT,
    DEFAULT_DAQ_PORT,
    DEFAULT_SAMPLE_RATE_HZ,
    KANAI_TAJIMI_DEFAULTS,
)
from hybrid_common.params import AUTOSTART, DISARM_RAMP, EXECUTOR, RUN_ID_PARAM, SERIALIZED_IO, Param

#: Kanai-Tajimi ``(omega_g rad/s, zeta_g, intensity)`` when the model has no ``ground_filter``.
KT_DEFAULTS = KANAI_TAJIMI_DEFAULTS

#: ``sample_rate``: 0 stands for the contract default (``hybrid_common.constants.DEFAULT_SAMPLE_RATE_HZ``).
_RATE = Param("sample_rate", DEFAULT_SAMPLE_RATE_HZ, "Sample rate of the plant; must equal the controller's.", "Hz",
              1e-3, 1e5, zero_means=f"the contract default {DEFAULT_SAMPLE_RATE_HZ:g} Hz")
_MODEL = Param("model", "", "Built-in model name or model file; '' = the design file's model, else "
                            "lu-skelton-5story.")
_DESIGN = Param("design_file", "", "Design file: the model and p (and its id) come from it.")
_CLOCK = Param("clock", "wall", "Stamps: 'wall' = ROS time, 'sim' = plant sample time with /clock published.",
               choices=("wall", "sim"))
_LOCKSTEP = Param("lockstep", False, "Lock-step: the next sample only after the command answering this one "
                                     "(implies clock 'sim').")
_WAIT_FOR = Param("wait_for_subscribers", 1, "Subscribers on structure/sensors before the run starts (command "
                                             "publishers are not counted: lock-step, the start handshake "
                                             "waits for this run's answer to sample 0).", "", 0, 1000)
_START_REPEAT = Param("start_repeat_period", 0.05, "Lock-step start handshake: sample 0 (same index, values and "
                                                   "stamp) is published again at this interval until the first "
                                                   "command of this run answering it arrives, then the run steps; "
                                                   "no answer within wait_timeout: it steps anyway (a lock-step "
                                                   "timeout). Not a late or missing sample.", "s", 1e-3, 10.0)
_START_GATE = Param("start_gate", "", "Node (a name in the plant's namespace) whose structure/sensors subscription "
                                     "starts the run, besides the wait_for_subscribers count (hybrid-testbed: its "
                                     "start gate, opened once the nodes are armed); a subscriber of any other node "
                                     "(a recorder started by hand) does not start it. '' = the count only.")
_SUMMARY = Param("summary_file", "", "Plant summary JSON (hybrid_common.contract.PLANT_SUMMARY_KEYS), written "
                                     "atomically when the record ends and at exit; '' = none.")
_TIMEOUT = Param("command_timeout", 0.0, "Command watchdog: with no command accepted for this long the applied "
                                         "force ramps to zero and stays zero until commands resume (commands "
                                         "answering a sample older than max(64 samples, this) are stale, never "
                                         "applied). At least one sample period.", "s", 1e-5, 1.0,
                 zero_means="max(3 sample periods, 0.1 s)")
_RAMP = Param("ramp_time", 0.0, "Command watchdog: linear ramp of the held force to zero once timed out "
                                "(0 = zero force at the first timed-out sample).", "s", 0.0, 1.0)
_MONITOR = Param("monitor_rate", 0.0, "Publishing rate of structure/response and structure/ground_acceleration "
                                      "(every m-th sample, m = round(sample_rate / monitor_rate)); sensors always "
                                      "at full rate.", "Hz", 1e-3, 1e5, dynamic=True, zero_means="full rate")

SIM_PARAMETERS: tuple[Param, ...] = (
    _MODEL, _DESIGN, _RATE,
    Param("ground_motion", "el_centro", "el_centro | northridge | loma_prieta | san_fernando (or an alias) | "
                                        "kanai_tajimi | sine | file | none | white_noise | chirp | sine_sweep."),
    Param("component", "hor1", "Component of a recorded motion (hor1, hor2, up)."),
    Param("ground_motion_file", "", "Two-column (t, a) file for ground_motion 'file'."),
    Param("file_units", "m/s^2", "Units of the ground-motion file.", choices=("m/s^2", "g")),
    Param("pga", 0.0, "Peak ground acceleration in model units.", "model units", 0.0, None,
          zero_means="keep the record's amplitude"),
    Param("pga_g", 0.0, "Peak ground acceleration in g (SI models only; not with pga).", "g", 0.0, None,
          zero_means="keep the record's amplitude"),
    Param("time_scale", 1.0, "Multiplies the record's time axis.", "", 1e-6, 1e6),
    Param("duration", 0.0, "Length of the run.", "s", 0.0, None,
          zero_means="the whole record, 20 s for synthetic motions"),
    Param("seed", 0, "Ground-motion and sensor-noise seed.", "", 0, 2**31 - 1),
    Param("evaluation_model", "", "Evaluation model (built-in name or YAML file, docs/evaluation_model.md): the "
                                  "plant is its exact sampled plant (building, sensors, actuators, delay, table) "
                                  "instead of the design model; the record and summary say which one ran; '' = the "
                                  "design model."),
    Param("sine_amplitude", 1.0, "Amplitude of ground_motion 'sine'.", "model units"),
    Param("sine_frequency", 1.0, "Frequency of ground_motion 'sine'.", "Hz", 0.0, None),
    Param("kt_omega_g", 0.0, "Kanai-Tajimi ground frequency.", "rad/s", 1e-9, None,
          zero_means=f"the model's ground_filter, else {KT_DEFAULTS[0]:g}"),
    Param("kt_zeta_g", 0.0, "Kanai-Tajimi ground damping ratio.", "", 1e-9, None,
          zero_means=f"the model's ground_filter, else {KT_DEFAULTS[1]:g}"),
    Param("kt_intensity", 0.0, "Kanai-Tajimi intensity.", "", 1e-12, None,
          zero_means=f"the model's ground_filter, else {KT_DEFAULTS[2]:g}"),
    Param("excitation_band_low", 0.5, "Lowest frequency of an identification excitation (white_noise, chirp, "
                                      "sine_sweep).", "Hz", 1e-6, None),
    Param("excitation_band_high", 20.0, "Highest frequency of an identification excitation (below Nyquist).", "Hz",
          1e-6, None),
    Param("excitation_rms", 0.5, "RMS ground acceleration of an identification excitation.", "model units", 1e-12,
          None),
    _CLOCK,
    Param("real_time_factor", 1.0, "Sim clock, not lock-step: samples per wall second = factor x sample_rate.",
          "", 1e-6, 1e6),
    _LOCKSTEP,
    Param("lockstep_timeout", 1.0, "Lock-step: wall time to wait for the command before stepping anyway "
                                   "(counted).", "s", 1e-4, 3600.0),
    _WAIT_FOR, _START_GATE, _START_REPEAT,
    Param("wait_timeout", 10.0, "Wall time to wait for the subscribers, and (lock-step) then for the answer to "
                                "sample 0; the run then starts (steps) anyway.", "s", 0.0, 3600.0),
    Param("exit_on_end", False, "Shut down (exit code 0) when the record ends."),
    _SUMMARY, _TIMEOUT, _RAMP,
    Param("record_file", "", "The plant's full-rate record (.npz, hybrid_common.contract.PLANT_RECORD_FIELDS), "
                             "written when the record ends and at exit; '' = none."),
    _MONITOR,
    SERIALIZED_IO,
    EXECUTOR,
    AUTOSTART,
    DISARM_RAMP,
    RUN_ID_PARAM,
)

BRIDGE_PARAMETERS: tuple[Param, ...] = (
    _MODEL, _DESIGN, _RATE,
    Param("allow_remote", False, "Allow non-loopback DAQ/listen addresses."),
    Param("daq_host", "127.0.0.1", "Address of the DAQ (actuator frames go there; sensor frames are accepted "
                                   "from there only)."),
    Param("daq_port", DEFAULT_DAQ_PORT, "UDP port where the DAQ listens for actuator frames.", "", 1, 65535),
    Param("daq_source_port", 0, "UDP port the DAQ sends its sensor frames from; frames from any other "
                                "address/port are dropped (counted as foreign).", "", 1, 65535,
          zero_means="daq_port"),
    Param("listen_host", "127.0.0.1", "Address the bridge receives sensor frames on."),
    Param("listen_port", DEFAULT_BRIDGE_PORT, "UDP port the bridge receives sensor frames on.", "", 1, 65535,
          zero_means="any free port"),
    Param("channel_map", "", "YAML channel map; '' = the model's default map."),
    Param("response_channels", True, "Default map: include the true-response channels."),
    Param("stale_periods", 5.0, "No sensor frame for this many sample periods: DAQ stale (counted).", "periods",
          1e-3, 1e6),
    Param("resync_frames", 3, "Consecutive in-order frames needed to accept a jump in the DAQ's sequence "
                              "numbers (long outage) or a new link id (DAQ restart).", "", 1, 1000),
    Param("daq_key_file", "", "File with the DAQ link's shared key (16-1024 bytes): every datagram is "
                              "authenticated with HMAC-SHA256, untagged or forged ones are dropped; '' = none."),
    _CLOCK, _LOCKSTEP, _WAIT_FOR, _START_GATE,
    Param("start_repeat_period", 0.05, "Lock-step start handshake: the first sensor sample (same index, values "
                                       "and stamp) is published again at this interval until the first command "
                                       "of this run answering it is forwarded, or the DAQ moves on (fake-daq "
                                       "--start-timeout); staleness is not judged meanwhile. Not a late or "
                                       "missing sample.", "s", 1e-3, 10.0),
    Param("keepalive_period", 0.1, "Keep-alive actuator frame (zero force, ref_seq 'no command') when nothing "
                                   "went out for this long.", "s", 1e-4, 60.0),
    Param("poll_period", 0.001, "Longest wait of the UDP reader thread before it checks staleness (frames are "
                                "handled as they arrive).", "s", 1e-5, 1.0),
    _SUMMARY, _TIMEOUT, _MONITOR,
    SERIALIZED_IO,
    EXECUTOR,
    Param("record_file", "", "The control PC's record (.npz, hybrid_common.contract.CONTROL_RECORD_FIELDS): one row "
                             "per sensor frame used, written at exit; '' = none."),
    Param("pretest", False, "Pre-test checks then tare before the controller gets a sample (structure_sim.pretest): "
                            "zero force answers each frame meanwhile; a failed check ends the run before any force "
                            "is commanded.  Not with lockstep (the checks measure a free-running DAQ)."),
    Param("check_s", 1.0, "Pretest: length of the check phase at rest.", "s", 0.01, 600.0),
    Param("tare_s", 1.0, "Pretest: length of the tare phase at rest (the mean of each channel is the offset "
                         "subtracted from then on).", "s", 0.001, 600.0),
    Param("tare_limit_position", 0.02, "Pretest: largest position offset the tare accepts (model units, m).", "",
          0.0, None),
    Param("tare_limit_velocity", 0.05, "Pretest: largest velocity offset the tare accepts (model units, m/s).", "",
          0.0, None),
    Param("tare_limit_acceleration", 0.5, "Pretest: largest acceleration offset the tare accepts (model units, "
                                          "m/s^2).", "", 0.0, None),
    Param("run_s", 0.0, "Length of the run phase; then the bridge ends the run (exit).", "s", 0.0, None,
          zero_means="no limit"),
    Param("end_gap_s", 0.0, "No sensor frame for this long once frames came (lock-step: since the answer to the "
                            "newest one): the bridge ends the run (final realtime status, exit).", "s",
          0.0, 3600.0, zero_means="never"),
    AUTOSTART,
    DISARM_RAMP,
    RUN_ID_PARAM,
)
