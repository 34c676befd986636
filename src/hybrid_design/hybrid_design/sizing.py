"""Size, memory and time of an SDP before it is built, and the memory limit it must fit in (issues 8 and 10).

One implementation for every SDP of the engine (Step A synthesis, the smallest reachable ``gamma1``, the
analysis SDP of a reduced-order design).  The interior-point solver (Clarabel) forms a KKT system with one dense
block of ``s x s`` per PSD cone of side ``d`` (``s = d (d + 1) / 2``, its number of scalar entries), coupled to
the ``n_vars`` scalar variables; its factor is practically dense.  With ``K = n_vars + sum s`` the peak resident
memory above the process's base is modelled as

    memory = 16 MiB + 1.75 * 8 bytes * K^2

calibrated on this machine against the measured peak RSS of Clarabel 0.11 on the generated SI buildings of
:mod:`hybrid_design.buildings` (Step A, full order; measured increase of ``ru_maxrss`` during the solve):

    stories  K      measured   model
    4        785    16.3 MB    24.2 MiB
    6        1723   43.1 MB    55.6 MiB
    8        3025   125 MB     138 MiB
    10       4691   290 MB     310 MiB

The fixed-controller analysis SDP of :mod:`hybrid_design.reduction` (one LMI in the closed-loop ``P``, every
entry of which enters every LMI entry) needs more per KKT entry; modelled with 4.0 instead of 1.75, calibrated
on the same buildings (measured 79 MiB at K = 1631, 201 MiB at K = 2711 with faer, ~440 MiB at K = 3604; model
97, 240, 412 MiB).

The time of one solve is modelled as ``7e-12 s * K^3`` per interior-point iteration and ~25 iterations (with the
scaled data of :mod:`hybrid_design.scaling` Clarabel takes 21-24 iterations; unscaled 55; 10 stories: 16 s
measured with the ``faer`` factorisation on a loaded 2-core machine).  It is a rough guide for the progress
output; the memory figure is the one that refuses.  A 40-floor Step A has ``K = 73361``: ~70 GiB, refused up
front instead of running the machine out of memory.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np
from hybrid_common.plant import StandardPlant

from .engine_options import MEMORY_LIMIT, EngineOptionError

MEMORY_FIXED_BYTES = 16 * 2**20
MEMORY_PER_KKT_ENTRY = 1.75 * 8.0
MEMORY_PER_KKT_ENTRY_ANALYSIS = 4.0 * 8.0  # the analysis LMI couples every entry of P: a denser KKT system
TIME_PER_K3_ITERATION_S = 7e-12
TYPICAL_IPM_ITERATIONS = 25
DEFAULT_MEMORY_FRACTION = 0.5  # default limit: this fraction of MemAvailable


#: What to do about a problem too large for the memory limit (options named as in :mod:`.engine_options`).
TOO_LARGE_HINT = ("use a model with fewer states (fewer floors, or fewer sensors/outputs), or the reduced-order "
                  "synthesis ({reduced_order}: the number of modes kept), or raise {memory_limit} if the machine "
                  "really has the memory")


class ProblemTooLargeError(EngineOptionError):
    """An SDP would not fit in the memory limit: ``size`` (the estimate), ``limit`` (bytes), ``default_limit``
    (True: the limit is the default, 50 % of the memory available) and ``hint`` (what to do)."""

    def __init__(self, size: SdpSize, limit: float, default_limit: bool, hint: str = TOO_LARGE_HINT) -> None:
        self.size, self.default_limit = size, default_limit
        default = " (the default: 50 % of the memory available)" if default_limit else ""
        super().__init__(MEMORY_LIMIT, f"{size.describe()} exceeds the memory limit {format_bytes(limit)}{default}: "
                         "refused before building it", limit, hint)

    def __reduce__(self) -> tuple:
        return type(self), (self.size, self.limit, self.default_limit, self.hint)


@dataclass(frozen=True)
class SdpSize:
    """Size of one SDP and the resources the interior-point solver will need for it."""

    what: str
    n_vars: int  # scalar decision variables
    lmi_dims: tuple[int, ...]  # side of each LMI (PSD cone)
    bytes_per_kkt_entry: float = MEMORY_PER_KKT_ENTRY

    @property
    def cone_entries(self) -> int:
        return sum(d * (d + 1) // 2 for d in self.lmi_dims)

    @property
    def kkt_dim(self) -> int:
        return self.n_vars + self.cone_entries

    @property
    def memory_bytes(self) -> float:
        return MEMORY_FIXED_BYTES + self.bytes_per_kkt_entry * float(self.kkt_dim) ** 2

    @property
    def time_s(self) -> float:
        return TIME_PER_K3_ITERATION_S * float(self.kkt_dim) ** 3 * TYPICAL_IPM_ITERATIONS

    def describe(self) -> str:
        dims = " and ".join(str(d) for d in self.lmi_dims)
        return (f"{self.what}: {self.n_vars} scalar variables, LMIs of dimension {dims}; estimated solver memory "
                f"{format_bytes(self.memory_bytes)}, time ~{format_seconds(self.time_s)}")

    def as_dict(self) -> dict[str, object]:
        return {"what": self.what, "n_vars": self.n_vars, "lmi_dims": list(self.lmi_dims),
                "memory_bytes": float(self.memory_bytes), "time_s": float(self.time_s)}


def step_a_size(n: int, m: int, ny: int, nw1: int, nz1: int, nz2: int, direct: bool,
                nw2_extra: int | None = None, what: str = "Step A SDP") -> SdpSize:
    """Size of the Step A SDP of :func:`hybrid_design.synthesis.solve_step_a` (docs/method.md section 4).

    ``n`` plant states, ``m`` inputs, ``ny`` measurements, ``nw1``/``nz1`` H-inf inputs/outputs, ``nz2`` H2
    outputs, ``direct`` (case A5: ``Dh`` is a variable), ``nw2_extra`` the H2 input count when the H2 channel has
    its own input (extra Lyapunov LMI).
    """
    n_vars = n * (n + 1) + n * n + n * ny + m * n + (m * ny if direct else 0) + nz2 * (nz2 + 1) // 2
    dims = [2 * n + nw1 + nz1, 2 * n + nz2]
    if nw2_extra is not None:
        dims.append(2 * n + nw2_extra)
    return SdpSize(what, int(n_vars), tuple(int(d) for d in dims))


def step_a_size_of(sp: StandardPlant, what: str = "Step A SDP") -> SdpSize:
    """:func:`step_a_size` of a :class:`hybrid_common.plant.StandardPlant`."""
    h, t = sp.hinf, sp.h2
    shared = t.Bw.shape == h.Bw.shape and np.array_equal(t.Bw, h.Bw) and np.array_equal(t.Dyw, h.Dyw)
    return step_a_size(sp.A.shape[0], sp.Bu.shape[1], sp.Cy.shape[0], h.Bw.shape[1], h.Cz.shape[0],
                       t.Cz.shape[0], sp.case == "A5", None if shared else t.Bw.shape[1], what)


def analysis_size(n_cl: int, nw1: int, nz1: int, nz2: int, nw2_extra: int | None = None,
                  what: str = "analysis SDP") -> SdpSize:
    """Size of the fixed-controller analysis SDP (closed-loop ``P`` of side ``n_cl``)."""
    dims = [n_cl + nw1 + nz1]
    if nw2_extra is not None:
        dims.append(n_cl + nw2_extra)
    return SdpSize(what, n_cl * (n_cl + 1) // 2, tuple(dims), MEMORY_PER_KKT_ENTRY_ANALYSIS)


def available_memory_bytes() -> float:
    """``MemAvailable`` of ``/proc/meminfo`` (bytes); falls back to total physical memory."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 4.0 * 2**30


def default_memory_limit() -> float:
    """Default limit for one SDP: 50 % of the memory available now."""
    return DEFAULT_MEMORY_FRACTION * available_memory_bytes()


_UNITS = {"": 1, "B": 1, "K": 2**10, "KB": 2**10, "KIB": 2**10, "M": 2**20, "MB": 2**20, "MIB": 2**20,
          "G": 2**30, "GB": 2**30, "GIB": 2**30, "T": 2**40, "TB": 2**40, "TIB": 2**40}


def parse_memory(text: str | float | int) -> float:
    """Bytes from ``'8G'``, ``'500MB'``, ``'1.5GiB'`` or a plain number of bytes (binary units)."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
        if not m or m.group(2).upper() not in _UNITS:
            raise EngineOptionError(MEMORY_LIMIT, f"expected a size like 8G, 500M or a number of bytes, got {text!r}")
        value = float(m.group(1)) * _UNITS[m.group(2).upper()]
    if not value > 0:
        raise EngineOptionError(MEMORY_LIMIT, f"must be > 0, got {text!r}")
    return value


def format_bytes(b: float) -> str:
    for unit, f in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= f:
            return f"{b / f:.1f} {unit}"
    return f"{b:.0f} B"


def format_seconds(s: float) -> str:
    if s < 90:
        return f"{s:.1f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def check_fits(size: SdpSize, memory_limit: float | None) -> SdpSize:
    """Raise :class:`ProblemTooLargeError` when ``size`` needs more than ``memory_limit`` bytes (``None``: the
    default limit)."""
    limit = default_memory_limit() if memory_limit is None else float(memory_limit)
    if size.memory_bytes > limit:
        raise ProblemTooLargeError(size, limit, memory_limit is None)
    return size
