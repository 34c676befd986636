# The lab-scale 5-story shear building (design model lab-5story-si: m = 200 kg, k = 2.2e5 N/m per story,
# modes 1.50 .. 10.0 Hz, tendons at 30 degrees with 2 kN tendon limit) as it stands on a small servo-hydraulic
# shake table, run at 500 Hz (T = 2 ms; hybrid_testbed/data/testbed/lab-5story-si.yaml).  The numbers are
# engineering assumptions of the size the issue that asked for this file (issue 16) and the ASCE benchmark
# papers describe (Spencer, Dyke & Deoskar 1998; Ohtori et al. 2004: an evaluation model that is not the design
# model); each one says what it rests on.  Schema: docs/evaluation_model.md.
name: lab-5story-si-table
design_model: lab-5story-si
description: >
  lab-5story-si on a servo-hydraulic table: 5-12 % softer stories, twice the design damping, 3 % more mass,
  16-bit position/velocity channels with noise, bias and rare dropouts, 30 Hz first-order actuators with stroke,
  rate and dead-band limits, 1.2 ms transport delay (0.6 samples at 500 Hz), 20 Hz table tracking.
building:
  factors:
    # A bolted lab frame is softer than its design model (joint flexibility, base plate): identified story
    # stiffnesses 5-12 % below nominal, unequal per story, inside the 10-30 % model error the issue names.
    stiffness: [0.90, 0.92, 0.88, 0.95, 0.93]
    # The design model has 0.5 % of critical in the first mode; bolted steel lab frames identify at about
    # 1 % (0.5-2 % is the usual range): twice the design damping.
    damping: 2.0
    # Sensors, cables, tendon anchors and bolts are not in the 200 kg floors: +3 % on every floor.
    mass: 1.03
sensors:
  position:
    # LVDT / laser displacement channels of +-100 mm full scale on a 16-bit ADC (step 200 mm / 65536 = 3.1 um):
    # the bare building's roof moves 60 mm under El Centro at 0.15 g (41 mm under Loma Prieta), the hybrid
    # design's about a third of that.
    range: 0.1           # m
    bits: 16
    # Conditioner noise of 0.01 % of full scale RMS (10 um), the order of LVDT conditioner data sheets.
    noise_percent: 0.01
    # Residual offset after zeroing at rest (thermal drift of the conditioner over a run): 20 um.
    bias: 2.0e-5         # m
    # One lost sample in 10 000 per channel (a missed conversion or datagram); the DAQ repeats the last value.
    dropout: 1.0e-4
    dropout_value: hold
  velocity:
    # Velocity channels (geophones / differentiated encoders) of +-1 m/s full scale on a 16-bit ADC
    # (step 31 um/s): the bare building's floors reach 0.64 m/s under El Centro at 0.15 g.
    range: 1.0           # m/s
    bits: 16
    noise_percent: 0.025 # 0.25 mm/s RMS: velocity channels are noisier than displacement channels
    bias: 1.0e-4         # m/s
    dropout: 1.0e-4
    dropout_value: hold
actuators:
  # Servo-hydraulic tendon actuators under force control: a small servo-valve opens at 50-100 Hz, and with the
  # control-structure interaction of the actuator on a flexible structure (Dyke et al. 1995) the closed force
  # loop is a lag of some tens of Hz: first order at 30 Hz, tau = 1 / (2 pi 30) = 5.3 ms (3x the highest mode).
  tau: 5.3e-3            # s
  # The device force limit is the model's (tendon tension 0..2 kN at 30 degrees: |story force| <= 1732 N);
  # no further force limit here.
  # Stroke: +-25 mm of actuator elongation (drift cos 30 degrees), a common short-stroke lab actuator; the bare
  # building's peak story drift at 0.15 g is 19-24 mm (elongation 17-21 mm), the hybrid design's about 6 mm.
  stroke_limit: 0.025    # m
  # Valve flow limit: the full 1.7 kN story force in about 12 ms.
  rate_limit: 1.5e5      # N/s
  # Servo-valve overlap and seal friction: no force below 0.2 % of the 2 kN rating.
  dead_band: 4.0         # N
# ADC conversion and anti-alias group delay (~0.5 ms), the loopback UDP round trip and the controller's
# computation (a fraction of a ms, docs/topic_contract.md) and the DAC update: 1.2 ms = 0.6 samples at 500 Hz.
delay: 1.2e-3            # s
table:
  # A small uniaxial table with a 1 t payload tracks its acceleration command to about 20 Hz (the El Centro and
  # Loma Prieta content of interest is below 10 Hz): second order at 20 Hz, zeta = 0.7.
  omega_n: 125.66        # rad/s = 2 pi 20 Hz
  zeta: 0.7
