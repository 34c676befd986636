# The 5-story building of Lu & Skelton (1998), exactly as in docs/method.md section 10 (normalised units).
name: lu-skelton-5story
description: >
  Lu & Skelton (1998) 5-story shear building, normalised units: m_i = 1, k_i0 = 0.5, d_i0 = 0.01414.
  Added story stiffness 0..0.5 and damping 0..9 d_i0; one force per floor; all floor displacements and
  the velocities of floors 1, 3, 5 measured without noise (case A5); z1 = drifts of stories 5..2 and the
  5 floor accelerations (F2 xdot, the reading that reproduces the paper).
units: normalised
sample_rate: 25.0  # Hz (samples per normalised time unit) the testbed runs this model at; highest mode 1.4 rad/s
floors:            # floor 1 (lowest) first; story i joins floor i to floor i-1
  - {mass: 1.0, story_stiffness: 0.5, story_damping: 0.01414}
  - {mass: 1.0, story_stiffness: 0.5, story_damping: 0.01414}
  - {mass: 1.0, story_stiffness: 0.5, story_damping: 0.01414}
  - {mass: 1.0, story_stiffness: 0.5, story_damping: 0.01414}
  - {mass: 1.0, story_stiffness: 0.5, story_damping: 0.01414}
devices:           # p = [k5..k1, d5..d1] as in the paper
  - {kind: stiffness, story: 5, lower: 0.0, upper: 0.5}
  - {kind: stiffness, story: 4, lower: 0.0, upper: 0.5}
  - {kind: stiffness, story: 3, lower: 0.0, upper: 0.5}
  - {kind: stiffness, story: 2, lower: 0.0, upper: 0.5}
  - {kind: stiffness, story: 1, lower: 0.0, upper: 0.5}
  - {kind: damping, story: 5, lower: 0.0, upper: 0.12726}
  - {kind: damping, story: 4, lower: 0.0, upper: 0.12726}
  - {kind: damping, story: 3, lower: 0.0, upper: 0.12726}
  - {kind: damping, story: 2, lower: 0.0, upper: 0.12726}
  - {kind: damping, story: 1, lower: 0.0, upper: 0.12726}
sensors:
  signals: [floor_1.position, floor_2.position, floor_3.position, floor_4.position, floor_5.position,
            floor_1.velocity, floor_3.velocity, floor_5.velocity]
  noise: 0.0
control:
  floors: [1, 2, 3, 4, 5]   # u = equivalent floor forces floor_1.force .. floor_5.force
  weight: 1.0               # z2 = weight * u
performance:
  - {kind: drift, story: 5}
  - {kind: drift, story: 4}
  - {kind: drift, story: 3}
  - {kind: drift, story: 2}
  - {kind: acceleration, floor: 5, reading: relative}
  - {kind: acceleration, floor: 4, reading: relative}
  - {kind: acceleration, floor: 3, reading: relative}
  - {kind: acceleration, floor: 2, reading: relative}
  - {kind: acceleration, floor: 1, reading: relative}
actuators:         # active braces, one per story (equivalent floor forces mapped by the controller)
  - {story: 1, type: brace, angle_deg: 0.0}
  - {story: 2, type: brace, angle_deg: 0.0}
  - {story: 3, type: brace, angle_deg: 0.0}
  - {story: 4, type: brace, angle_deg: 0.0}
  - {story: 5, type: brace, angle_deg: 0.0}
