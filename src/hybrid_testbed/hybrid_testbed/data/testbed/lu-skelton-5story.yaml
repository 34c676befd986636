# hybrid-testbed: the paper's building (Lu & Skelton 1998, normalised units) under El Centro 1940.
# The model's first mode is 0.2 rad/s (period 31 time units), so the record's time axis is stretched by
# time_scale = 10 (docs/topic_contract.md, "Normalised models and time"): its strong part then excites the
# lower modes.  300 time units at 25 samples per unit = 7501 lock-step samples (~25 wall s on 2 cores).
name: lu-skelton-5story
model: lu-skelton-5story
design:
  mode: hybrid          # computed with the design engine (cached); or give `file: path/to/design.yaml`
  gamma1: 10.0          # the paper's H-infinity limit
ground_motion:
  kind: el_centro       # PEER RSN6 Imperial Valley 1940, El Centro ELC180 (component hor1)
  component: hor1
  pga: 1.0              # model units (normalised)
  time_scale: 10.0
  duration: 300.0       # time units (s of simulated time); 0 = whole record
lockstep: true          # sim time, each step waits for the controller: deterministic, faster than real time
lockstep_timeout: 2.0   # wall s
discretisation: zoh
plant: sim              # sim (structure-sim) | bridge (fake-daq behind testbed-bridge, loopback UDP); --plant
record: ''              # FILE.mcap: record the contract topics with hybrid-record; --record
