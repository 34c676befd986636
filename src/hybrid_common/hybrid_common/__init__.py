"""hybrid_common: what every package of the suite shares.

The building model and its structural matrices, the descriptor plant, the actuator mapping, design-file I/O,
the topic contract (names, types, QoS, rates, monitoring decimation, header stamps), the constants, the exit-code
table, the ROS runtime helpers, atomic file writing and the one BLAS thread count of the numerics.
Nothing here imports a sibling package of the suite; every other package depends on this one.
"""
