# A DAQ-mode test of the lab-5story-si table (docs/config.md, "DAQ mode"): `hybrid-testbed examples/lab_daq_test.yaml`.
# The DAQ is not started by the launcher: it must be streaming (or waiting for the control PC) at daq_host:daq_port.
name: lab_daq_test
model: lab-5story-si
design:
  mode: active            # p = 0: nothing to install on the table
  gamma1: 5.0
sample_rate: 500.0        # Hz: the DAQ's rate (the check frame_rate holds it to 0.5 %)
plant: daq
daq_host: 127.0.0.1       # the DAQ; another host needs allow_remote: true
daq_port: 50001
listen_host: 127.0.0.1    # this PC
listen_port: 50000
channel_map: lab_daq.yaml # relative to this file
allow_remote: false
daq_end_gap: 0.5          # s of DAQ silence that end the run
ground_motion:
  duration: 0.0           # s of run phase; 0 = until the DAQ stops
pretest:
  check_s: 1.0            # s at rest: rate, gaps, channels alive / not saturated, noise floor, round trip
  tare_s: 1.0             # s at rest: the offsets, subtracted from then on
  tare_limit_position: 0.02       # m
  tare_limit_velocity: 0.05       # m/s
  tare_limit_acceleration: 0.5    # m/s^2
