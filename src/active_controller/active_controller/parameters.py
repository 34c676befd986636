"""The parameter table of the ``active_controller`` node (one row per parameter; ``docs/parameters.md``).

Declared with :func:`hybrid_common.params.declare_table`; the dynamic rows are validated with
:func:`hybrid_common.params.check` in the node's on-set callback.  Not in the table (their names and defaults come
from the design file, i.e. from the model): ``p.<device>`` (the passive parameters the controller is validated
against, model units) and the controller matrices ``Ac``, ``Bc``, ``Cc``, ``Dc`` (row-major doubles) with
``Ac_shape`` .. ``Dc_shape`` (``[rows, cols]``); all of them are settable at runtime (validated together).
"""

from __future__ import annotations

from hybrid_common.constants import DEFAULT_DISCRETISATION, DEFAULT_SAMPLE_RATE_HZ, G_STD
from hybrid_common.params import AUTOSTART, DISARM_RAMP, EXECUTOR, RUN_ID_PARAM, SERIALIZED_IO, Param

from active_controller.plausibility import DEFAULT_MARGIN

#: Tolerance of the agreement between ``sample_rate`` and the measured sensor rate (fraction).
RATE_TOLERANCE = 0.2
#: Sensor periods that must be measured before a runtime ``sample_rate`` is checked against them.
RATE_MIN_SAMPLES = 20
#: Choices of ``anti_windup``.
ANTI_WINDUP = ("conditioning", "none")
#: Default design PGA of the plausibility limits when the run gives none (1 g, model acceleration units; the
#: testbed launcher passes the run's ground-motion PGA).
DEFAULT_PLAUSIBILITY_PGA = 1.0 * G_STD

CONTROLLER_PARAMETERS: tuple[Param, ...] = (
    Param("design_file", "", "Design file (YAML or JSON written by hybrid-design) holding the model, p and the "
          "controller K; required.", unit="path"),
    Param("model", "", "Built-in model name or model file overriding the design's embedded model (its sensor and "
          "input names must equal the design's); '' = the design's model."),
    Param("design_id", "", "Id of the design in force (reported in the status); '' at start = the design file's "
          "id. Changes only together with a new K (or p), to an id other than the running one.", dynamic=True),
    Param("design_fingerprint", "", "Fingerprint of the model, p and K in force (hybrid_common.controller_params."
          "design_fingerprint), computed at start; a new K or p is accepted only with the fingerprint of the model "
          "and p in force with that K (a design of another model or p is refused).", dynamic=True),
    Param("sample_rate", DEFAULT_SAMPLE_RATE_HZ, "Rate the controller is discretised at; must equal the plant's "
          "sensor rate. A runtime change is refused (with both numbers) unless it agrees within 20 % with the "
          "sensor rate measured from the stamps, once 20 periods are measured.", unit="Hz", low=0.01,
          high=100000.0, dynamic=True),
    Param("discretisation", DEFAULT_DISCRETISATION,
          "Discretisation of the continuous design: zero-order hold or Tustin.",
          choices=("zoh", "tustin"), dynamic=True),
    Param("actuator_tau", 0.0, "First-order actuator lag (tau s' + s = c) a new K is validated with: refused when the "
          "sampled closed loop with it and transport_delay is unstable, naming the margin it misses (delay_s, "
          "actuator_bandwidth_hz).", unit="s", low=1e-9, high=10.0, zero_means="ideal actuators"),
    Param("actuator_omega_n", 0.0, "Second-order actuator (with actuator_zeta; not with actuator_tau) a new K is "
          "validated with.", unit="rad/s", low=1e-6, high=1e7, zero_means="not second order"),
    Param("actuator_zeta", 0.0, "Damping ratio of the second-order actuator.", low=1e-6, high=100.0,
          zero_means="not second order"),
    Param("transport_delay", 0.0, "Transport delay of the commands (fractional samples allowed) a new K is validated "
          "with.", unit="s", low=1e-9, high=10.0, zero_means="none"),
    Param("evaluation_model", "", "Evaluation model (built-in name or file, docs/evaluation_model.md) whose actuators "
          "and delay a new K is validated with (not with actuator_* / transport_delay); '' = none."),
    Param("require_stable_controller", True, "Refuse controllers whose own Ac is unstable (they diverge whenever "
          "the loop opens).", dynamic=True, safety=True),
    Param("stale_timeout", 0.0, "Sensors are stale (safe_hold, zero force, state reset on resumption) when no "
          "valid sample arrived for this long.", unit="s", low=0.001, high=10.0,
          dynamic=True, safety=True, zero_means="5 sample periods"),
    Param("future_stamp_periods", 10.0, "A sample whose stamp leads the receiving clock by more than this many sample "
          "periods beyond the largest lead of the valid samples so far is a stamp_future fault (zero force; it "
          "does not become the reference for the next stamps).", unit="sample periods", low=2.0, high=1e6,
          dynamic=True, safety=True),
    Param("fault_reset_samples", 5, "After this many consecutive faulty samples (malformed, implausible, stamp, "
          "overflow) the controller state is reset to zero at the next valid sample; a shorter fault episode leaves "
          "the state as it was before the fault.", unit="samples", low=1, high=100000, dynamic=True, safety=True),
    Param("plausibility", True, "Check every sample against the plausibility limits (value and rate of change per "
          "signal); an implausible sample is a fault: zero force, not entered into the controller state.",
          dynamic=True, safety=True),
    Param("plausibility_pga", DEFAULT_PLAUSIBILITY_PGA, "Design PGA of the plausibility limits: each limit is "
          "plausibility_margin times the expected peak response of that signal in the closed loop (the model at the "
          "design's p with the running K) to Kanai-Tajimi ground motion of this peak (closed-loop covariance, "
          "active_controller.plausibility); hybrid-testbed sets it to the run's ground-motion PGA; default 1 g.",
          unit="model acceleration units (m/s^2 for SI)", low=1e-9, high=1e6, dynamic=True, safety=True),
    Param("plausibility_margin", DEFAULT_MARGIN, "Multiple of the expected peak response at plausibility_pga a "
          "plausibility limit allows (value and rate of change).", low=1.0, high=1e6, dynamic=True, safety=True),
    Param("sensor_checks", True, "Detect sensors that stop telling the truth (docs/sensor_supervision.md): a "
          "stuck channel, a frozen stream, displacement/velocity sign or scale faults; each is a fault (zero force, "
          "counted as stuck_channel, frozen_sensors, inconsistent_sensors). A change restarts the detectors (clears "
          "a latched inconsistent_sensors).", dynamic=True, safety=True),
    Param("stuck_time", 0.25, "A signal that has not changed beyond its noise floor for this long while another "
          "signal moves is a stuck_channel fault (zero force from the first sample after this time).", unit="s",
          low=0.001, high=60.0, dynamic=True, safety=True,
          zero_means="off"),
    Param("frozen_time", 0.1, "No signal changed beyond its noise floor for this long while frames keep coming, and "
          "the structure was moving (or a velocity reads nonzero): a frozen_sensors fault.", unit="s", low=0.001,
          high=60.0, dynamic=True, safety=True,
          zero_means="off"),
    Param("consistency_window", 0.1, "Window of the displacement/velocity cross-check of every floor with both "
          "measured: the displacement change against the integrated velocity (inconsistent_sensors, latched).",
          unit="s", low=0.001, high=60.0, dynamic=True, safety=True,
          zero_means="off"),
    Param("consistency_tolerance", 0.3, "Largest relative disagreement of the displacement change and the integrated "
          "velocity over consistency_window (a sign flip disagrees by 2, a gain error a by |1 - a| / max(1, |a|)).",
          low=0.01, high=0.99, dynamic=True, safety=True),
    Param("position_limit", 0.0, "Largest plausible |floor displacement| (every position signal).",
          unit="m (model units)", low=1e-12, high=1e9, dynamic=True, safety=True,
          zero_means="derived from the model per floor"),
    Param("velocity_limit", 0.0, "Largest plausible |floor velocity| (every velocity signal).",
          unit="m/s (model units)", low=1e-12, high=1e9, dynamic=True, safety=True,
          zero_means="derived from the model per floor"),
    Param("position_rate_limit", 0.0, "Largest plausible change of a displacement signal between two consecutive "
          "valid samples, per second of their stamp difference.", unit="m/s (model units)", low=1e-12, high=1e12,
          dynamic=True, safety=True, zero_means="the derived velocity limit of that floor"),
    Param("velocity_rate_limit", 0.0, "Largest plausible change of a velocity signal between two consecutive valid "
          "samples, per second of their stamp difference.", unit="m/s^2 (model units)", low=1e-12, high=1e12,
          dynamic=True, safety=True, zero_means="the derived acceleration limit of that floor"),
    Param("anti_windup", "conditioning", "Actuator saturation fed back into the controller state: 'conditioning' "
          "updates the state with the applied (saturated) floor forces through a back-calculation gain, 'none' "
          "runs the linear controller.", choices=ANTI_WINDUP, dynamic=True, safety=True),
    Param("monitor_rate", 0.0, "Rate of the monitoring topics controller/floor_forces and actuators/tendon_tension "
          "(every n-th sample, n = round(sample_rate / monitor_rate)); actuators/command is always published for "
          "every sample.", unit="Hz", low=0.001, high=100000.0, dynamic=True, zero_means="every sample"),
    Param("summary_file", "", "JSON summary written atomically at exit: samples, latency_us {p50, p99, max} "
          "(sensor callback entry to command published), cpu_percent (of one core), faults by kind; '' = none.",
          unit="path"),
    Param("passive_emulation", False, "passive: emulated: the actuators add the story forces of the design's "
          "passive story devices, -k_i drift_i - c_i drift_rate_i from the measured signals (active_controller."
          "passive_emulation), gated by the arming like the active force and published apart on "
          "controller/passive_forces; the building is bare. false: the devices are installed."),
    Param("passive_force_limit", 0.0, "passive_emulation: limit of each emulated story force, apart from the actuator "
          "limits of the active force.", unit="N (model units)", low=1e-12, high=1e12, zero_means="no limit"),
    SERIALIZED_IO,
    EXECUTOR,
    AUTOSTART,
    DISARM_RAMP,
    RUN_ID_PARAM,
)
