# hybrid-testbed: the lab-scale 5-story shake-table building (SI, first mode 1.50 Hz) under El Centro 1940
# scaled to 0.15 g (tendon forces stay below their 2 kN limit), first 15 s of the record at 500 Hz.
name: lab-5story-si
model: lab-5story-si
design:
  mode: hybrid          # computed with the design engine (cached); or give `file: path/to/design.yaml`
  gamma1: 5.0
ground_motion:
  kind: el_centro       # PEER RSN6 Imperial Valley 1940, El Centro ELC180 (component hor1)
  component: hor1
  pga_g: 0.15           # g (SI models only); or `pga` in m/s^2
  time_scale: 1.0
  duration: 15.0        # s; 0 = whole record
lockstep: true
lockstep_timeout: 2.0   # wall s
discretisation: zoh
plant: sim              # sim (structure-sim) | bridge (fake-daq behind testbed-bridge, loopback UDP); --plant
record: ''              # FILE.mcap: record the contract topics with hybrid-record; --record
