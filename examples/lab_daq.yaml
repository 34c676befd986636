# The DAQ channel map of the lab-5story-si shake table (docs/daq_protocol.md, "Channel map"):
# physical = scale * raw + offset, physical in the model's SI units; range = the channel's full scale in
# raw DAQ units (a reading there is saturated: the pre-test check `saturated`).
units: SI
sensor_frame:
  channels: 24
  map:
    - {channel: 0, signal: floor_1.position, scale: 0.001, range: [-100.0, 100.0]}     # LVDT, mm
    - {channel: 1, signal: floor_2.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 2, signal: floor_3.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 3, signal: floor_4.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 4, signal: floor_5.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 5, signal: floor_1.velocity, range: [-1.0, 1.0]}                   # velocity transducer, m/s
    - {channel: 6, signal: floor_3.velocity, range: [-1.0, 1.0]}
    - {channel: 7, signal: floor_5.velocity, range: [-1.0, 1.0]}
    - {channel: 8, signal: ground.acceleration, scale: 9.80665, range: [-2.0, 2.0]}        # table accelerometer, g
    - {channel: 9, signal: response.floor_1.position, scale: 0.001, range: [-100.0, 100.0]}  # reference LVDTs, mm
    - {channel: 10, signal: response.floor_2.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 11, signal: response.floor_3.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 12, signal: response.floor_4.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 13, signal: response.floor_5.position, scale: 0.001, range: [-100.0, 100.0]}
    - {channel: 14, signal: response.floor_1.velocity, range: [-1.0, 1.0]}  # m/s
    - {channel: 15, signal: response.floor_2.velocity, range: [-1.0, 1.0]}
    - {channel: 16, signal: response.floor_3.velocity, range: [-1.0, 1.0]}
    - {channel: 17, signal: response.floor_4.velocity, range: [-1.0, 1.0]}
    - {channel: 18, signal: response.floor_5.velocity, range: [-1.0, 1.0]}
    - {channel: 19, signal: response.floor_1.acceleration, scale: 9.80665, range: [-2.0, 2.0]}  # floor accelerometers (absolute), g
    - {channel: 20, signal: response.floor_2.acceleration, scale: 9.80665, range: [-2.0, 2.0]}
    - {channel: 21, signal: response.floor_3.acceleration, scale: 9.80665, range: [-2.0, 2.0]}
    - {channel: 22, signal: response.floor_4.acceleration, scale: 9.80665, range: [-2.0, 2.0]}
    - {channel: 23, signal: response.floor_5.acceleration, scale: 9.80665, range: [-2.0, 2.0]}
actuator_frame:                 # command in kN: raw = force / 1000
  channels: 5
  map:
    - {channel: 0, signal: story_1.tendon, scale: 1000.0}
    - {channel: 1, signal: story_2.tendon, scale: 1000.0}
    - {channel: 2, signal: story_3.tendon, scale: 1000.0}
    - {channel: 3, signal: story_4.tendon, scale: 1000.0}
    - {channel: 4, signal: story_5.tendon, scale: 1000.0}
