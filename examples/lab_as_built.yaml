# The lab-5story-si table AS BUILT, as the fake DAQ simulates it in the README's DAQ-mode example: every
# story 15 % softer than the design model (1.87e5 instead of 2.2e5 N/m) and 10 um / 10 um/s sensor noise.
# The control PC never sees this file: its design is for lab-5story-si; the `predicted` row shows the gap.
# A lab-scale 5-story shake-table building in SI units (kg, N/m, N s/m, m, s).
# Uniform floors: m = 200 kg, k = 2.2e5 N/m per story -> first mode 1.50 Hz; story damping
# d = 233 N s/m (stiffness-proportional, 0.5 % in the first mode). Added devices as in the paper:
# 0..k0 stiffness, 0..9 d0 damping. Tendons at 30 degrees with pretension, 2 kN force limit.
name: lab-5story-si-as-built
description: >
  Lab-scale 5-story shear building for a shake table (SI): m = 200 kg per floor, story stiffness
  2.2e5 N/m, story damping 233 N s/m, first natural frequency 1.50 Hz. Tendon actuators on every story.
units: SI
sample_rate: 500.0         # Hz: the rate the testbed runs this model at (plant, controller, design margins)
floors:
  - {mass: 200.0, story_stiffness: 1.87e+5, story_damping: 233.0}
  - {mass: 200.0, story_stiffness: 1.87e+5, story_damping: 233.0}
  - {mass: 200.0, story_stiffness: 1.87e+5, story_damping: 233.0}
  - {mass: 200.0, story_stiffness: 1.87e+5, story_damping: 233.0}
  - {mass: 200.0, story_stiffness: 1.87e+5, story_damping: 233.0}
devices:
  - {kind: stiffness, story: 5, lower: 0.0, upper: 2.2e5}
  - {kind: stiffness, story: 4, lower: 0.0, upper: 2.2e5}
  - {kind: stiffness, story: 3, lower: 0.0, upper: 2.2e5}
  - {kind: stiffness, story: 2, lower: 0.0, upper: 2.2e5}
  - {kind: stiffness, story: 1, lower: 0.0, upper: 2.2e5}
  - {kind: damping, story: 5, lower: 0.0, upper: 2097.0}
  - {kind: damping, story: 4, lower: 0.0, upper: 2097.0}
  - {kind: damping, story: 3, lower: 0.0, upper: 2097.0}
  - {kind: damping, story: 2, lower: 0.0, upper: 2097.0}
  - {kind: damping, story: 1, lower: 0.0, upper: 2097.0}
sensors:
  signals: [floor_1.position, floor_2.position, floor_3.position, floor_4.position, floor_5.position,
            floor_1.velocity, floor_3.velocity, floor_5.velocity]
  noise: 1.0e-5            # m, m/s: the transducers' noise
control:
  floors: [1, 2, 3, 4, 5]
  weight: 1.0e-3          # z2 = 1e-3 u: control energy in kN^2 per unit-intensity ground noise
performance:
  - {kind: drift, story: 5, weight: 100.0}     # drift in cm
  - {kind: drift, story: 4, weight: 100.0}
  - {kind: drift, story: 3, weight: 100.0}
  - {kind: drift, story: 2, weight: 100.0}
  - {kind: drift, story: 1, weight: 100.0}
  - {kind: acceleration, floor: 5, reading: relative}
  - {kind: acceleration, floor: 4, reading: relative}
  - {kind: acceleration, floor: 3, reading: relative}
  - {kind: acceleration, floor: 2, reading: relative}
  - {kind: acceleration, floor: 1, reading: relative}
actuators:
  - {story: 1, type: tendon, angle_deg: 30.0, force_limit: 2000.0, pretension: 1000.0}
  - {story: 2, type: tendon, angle_deg: 30.0, force_limit: 2000.0, pretension: 1000.0}
  - {story: 3, type: tendon, angle_deg: 30.0, force_limit: 2000.0, pretension: 1000.0}
  - {story: 4, type: tendon, angle_deg: 30.0, force_limit: 2000.0, pretension: 1000.0}
  - {story: 5, type: tendon, angle_deg: 30.0, force_limit: 2000.0, pretension: 1000.0}
