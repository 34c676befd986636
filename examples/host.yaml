# hybrid-control-host parameters for the lab-5story-si table, one section per node (docs/parameters.md):
#   hybrid-design --model lab-5story-si --mode active --gamma1 5 --out out/design.yaml
#   hybrid-control-host --plant bridge --ros-args --params-file examples/host.yaml
# Paths are relative to the directory it is started from.  On the lab network set daq_host / listen_host to the
# DAQ's and this PC's addresses and allow_remote: true.
/testbed_bridge:
  ros__parameters:
    design_file: out/design.yaml
    sample_rate: 500.0
    allow_remote: false
    daq_host: 127.0.0.1
    daq_port: 50001
    listen_host: 127.0.0.1
    listen_port: 50000
    channel_map: examples/lab_daq.yaml
    wait_for_subscribers: 0      # no launcher: start at once
    pretest: true                # check and tare at rest before the controller gets a sample
    check_s: 1.0
    tare_s: 1.0
    end_gap_s: 0.5               # exit when the DAQ stops
    record_file: out/testbed_bridge.record.npz
    summary_file: out/testbed_bridge.summary.json
    monitor_rate: 50.0
/active_controller:
  ros__parameters:
    design_file: out/design.yaml
    sample_rate: 500.0
    monitor_rate: 50.0
    summary_file: out/active_controller.summary.json
