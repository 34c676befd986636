"""ROS-free tests of the plant loop: command validation, zero-order hold, zero force on malformed commands, the
record timeline."""

from __future__ import annotations

import numpy as np
from hybrid_common.model import load_model
from structure_sim.plant_loop import PlantLoop

MODEL = load_model("lab-5story-si")
NAMES = [a.name for a in MODEL.actuators]


def test_command_held_mapped_and_permutation_accepted():
    loop = PlantLoop(MODEL, 0.01, np.zeros(5))
    assert loop.set_command(NAMES[::-1], [5.0, 4.0, 3.0, 2.0, 1.0]) is None
    np.testing.assert_allclose(loop.story_forces, [1, 2, 3, 4, 5])
    # f = T s by hand: floor i gets s_i - s_{i+1}
    np.testing.assert_allclose(loop.floor_forces, [1 - 2, 2 - 3, 3 - 4, 4 - 5, 5])
    assert loop.counters.accepted == 1


def test_malformed_commands_zero_force_and_counted():
    loop = PlantLoop(MODEL, 0.01, np.zeros(5))
    loop.set_command(NAMES, [10.0] * 5)
    bad = [
        (NAMES[:4], [1.0] * 4),                          # wrong length
        (NAMES, [1.0] * 4),                              # effort length mismatch
        (NAMES[:4] + ["story_9.tendon"], [1.0] * 5),     # unknown name
        (NAMES[:4] + NAMES[:1], [1.0] * 5),              # duplicate
        (NAMES, [1.0, np.nan, 1.0, 1.0, 1.0]),           # NaN
    ]
    for names, eff in bad:
        loop.story_forces[:] = 7.0
        reason = loop.set_command(names, eff)
        assert reason
        np.testing.assert_array_equal(loop.story_forces, 0.0)
    assert loop.counters.malformed == len(bad) and loop.counters.accepted == 1


def test_physical_clip():
    loop = PlantLoop(MODEL, 0.01, np.zeros(5))
    assert loop.set_command(NAMES, [5000.0, 0, 0, 0, -5000.0]) is None
    lim = 2000.0 * np.cos(np.radians(30.0))
    np.testing.assert_allclose(loop.story_forces, [lim, 0, 0, 0, -lim])
    assert loop.counters.clipped == 1


def test_timeline_and_zoh_force_response():
    """Constant floor force from rest, no ground motion: q(t) -> static K^-1 f; abs. accel at t=0 is M^-1 f."""
    ag = np.zeros(3001)
    loop = PlantLoop(MODEL, 0.01, ag, p=MODEL.p_from_dict({f"story_{i}.damping": 2000.0 for i in range(1, 6)}))
    loop.set_command(NAMES, [0, 0, 0, 0, 100.0])  # roof pushed by +100 N, floor 4 by -100 N
    t0, r0 = loop.advance()
    assert t0 == 0.0
    np.testing.assert_allclose(r0.abs_acc, [0, 0, 0, -0.5, 0.5])
    n = 1
    while not loop.done:
        t, r = loop.advance()
        n += 1
    assert n == 3001 and abs(t - 30.0) < 1e-9
    # static deflection: only story 5 stretches, by 100 N / 2.2e5 N/m
    np.testing.assert_allclose(r.q, [0, 0, 0, 0, 100 / 2.2e5], atol=1e-3 * 100 / 2.2e5)
