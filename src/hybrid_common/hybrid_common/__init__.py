"""hybrid_common: what every package of the suite shares.

The building model and its structural matrices, the descriptor plant, the actuator mapping, design-file I/O,
the topic contract (names, types, QoS, rates), the constants, the exit-code table and the ROS runtime helpers.
Nothing here imports a sibling package of the suite; every other package depends on this one.
"""
