"""Generated SI shear buildings for benchmarks and tests (issue 10's description of a user's building).

The numbers are **illustrative**, not a real structure: floor masses spread over 2.2-3.2e5 kg (heavier at the
bottom, seeded unevenness), story stiffness from 4.0e8 N/m (story 1) down to 1.6e8 N/m (roof), story damping
stiffness-proportional with 2 % of critical in the first mode, a stiffness device (0..k_i) and a damper device
(0..9 d_i) on every story, all floor displacements and every other floor's velocity (floors 1, 3, 5, ...)
measured without noise (case A5), ``z1`` = the drifts of every story weighted by 100 (cm) and every floor's
relative acceleration, one force per floor with control weight 1e-6 (``z2 = 1e-6 u``, u in N).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def si_building(n_floors: int, seed: int = 0, damping_ratio: float = 0.02, drift_weight: float = 100.0,
                control_weight: float = 1e-6) -> dict[str, Any]:
    """Model dictionary (the file format of ``hybrid_common.model``) of an ``n_floors``-story SI building."""
    if n_floors < 2:
        raise ValueError(f"n_floors: must be >= 2, got {n_floors}")
    rng = np.random.default_rng([int(seed), int(n_floors)])
    t = np.linspace(0.0, 1.0, n_floors)
    masses = 3.2e5 - 1.0e5 * t + rng.uniform(-0.15e5, 0.15e5, n_floors)
    masses = np.clip(masses, 2.2e5, 3.2e5)
    stiffness = 4.0e8 - 2.4e8 * t
    # first natural frequency of the bare building, then stiffness-proportional damping with zeta in mode 1
    N = n_floors
    K = np.zeros((N, N))
    for i, k in enumerate(stiffness):
        K[i, i] += k
        if i > 0:
            K[i - 1, i - 1] += k
            K[i, i - 1] -= k
            K[i - 1, i] -= k
    w1 = float(np.sqrt(np.min(np.linalg.eigvals(np.linalg.solve(np.diag(masses), K)).real)))
    damping = 2.0 * damping_ratio / w1 * stiffness
    sig = lambda x: float(f"{x:.4g}")  # noqa: E731  (readable numbers in the file)
    floors = [{"mass": sig(m), "story_stiffness": sig(k), "story_damping": sig(d)}
              for m, k, d in zip(masses, stiffness, damping)]
    devices = ([{"kind": "stiffness", "story": s, "lower": 0.0, "upper": floors[s - 1]["story_stiffness"]}
                for s in range(1, N + 1)]
               + [{"kind": "damping", "story": s, "lower": 0.0, "upper": sig(9 * floors[s - 1]["story_damping"])}
                  for s in range(1, N + 1)])
    signals = [f"floor_{i}.position" for i in range(1, N + 1)] + [f"floor_{i}.velocity" for i in range(1, N + 1, 2)]
    performance = ([{"kind": "drift", "story": s, "weight": drift_weight} for s in range(1, N + 1)]
                   + [{"kind": "acceleration", "floor": f, "reading": "relative"} for f in range(1, N + 1)])
    return {
        "name": f"generated-{N}story-si",
        "description": f"Generated {N}-story SI shear building (illustrative numbers, hybrid_design.buildings)",
        "units": "SI",
        "floors": floors,
        "devices": devices,
        "sensors": {"signals": signals, "noise": 0.0},
        "control": {"floors": list(range(1, N + 1)), "weight": control_weight},
        "performance": performance,
    }
