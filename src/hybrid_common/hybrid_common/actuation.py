"""Actuator mapping: equivalent floor forces <-> per-story actuator forces (ROS-free, shared by sim and controller).

Conventions are those of :mod:`hybrid_common.model`: an actuator at story ``i`` pushes floor ``i`` with its
horizontal story force ``+s_i`` and floor ``i-1`` with ``-s_i`` (story 1: the ground takes the reaction).  The
floor forces of all ``N`` floors are ``f = T s`` with ``T`` the ``(N, n_act)`` incidence matrix.

* :meth:`ActuatorMap.story_forces` solves ``T s = f`` for the equivalent floor forces ``u`` of the design
  (``model.control_floors`` order).  If the actuators can produce ``u`` on the control floors with *zero* force
  on every other floor, that exact solution is used (minimum norm if several exist).  Otherwise, if ``T``
  restricted to the control floors has full row rank, ``T_c s = u`` is solved exactly (minimum norm) and the
  unavoidable reactions on non-control floors are reported by :meth:`ActuatorMap.floor_forces`.  If neither
  holds, :class:`ActuationError` is raised when the map is built.
* :meth:`ActuatorMap.saturate` applies the device limits: braces ``s`` clipped to ``+-force_limit``; tendons are
  tension-only pairs with pretension ``T0`` at angle ``theta`` from the horizontal:
  ``T_a = T0 + s / (2 cos theta)``, ``T_b = T0 - s / (2 cos theta)``, each clipped to ``[0, force_limit]``, and the
  achieved story force is ``(T_a - T_b) cos theta``.

Units: forces in N (SI models) or normalised force units; angles in degrees in the model, radians nowhere public.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import BuildingModel, ModelError


class ActuationError(ModelError):
    """The actuators cannot realise the requested floor forces, or an input has the wrong shape/value."""


#: ``all`` of a boolean array without the ``ndarray.all`` method's Python wrapper (``numpy._core._methods``)
_ALL_TRUE = np.logical_and.reduce


@dataclass(frozen=True)
class ActuatorCommand:
    """Result of mapping a floor-force request to the actuators.

    ``requested``: story forces solving ``T s = f`` before saturation (N); ``achieved``: after saturation (N);
    ``tensions``: ``(n_act, 2)`` tendon tensions ``[T_a, T_b]`` (N, >= 0) for tendons, ``NaN`` rows for braces;
    ``saturated``: per actuator, whether a limit was active.
    """

    requested: np.ndarray
    achieved: np.ndarray
    tensions: np.ndarray
    saturated: np.ndarray


def incidence_matrix(model: BuildingModel) -> np.ndarray:
    """``(N, n_act)`` matrix ``T`` with ``f = T s``: column ``a`` has +1 on floor ``story`` and -1 on ``story-1``."""
    N = model.n_floors
    T = np.zeros((N, len(model.actuators)))
    for a, act in enumerate(model.actuators):
        T[act.story - 1, a] = 1.0
        if act.story > 1:
            T[act.story - 2, a] = -1.0
    return T


class ActuatorMap:
    """Floor-force <-> story-force mapping and device saturation for one model."""

    def __init__(self, model: BuildingModel, rtol: float = 1e-10) -> None:
        if not model.actuators:
            raise ActuationError("actuators: the model lists no actuators; cannot map floor forces to devices")
        names = [a.name for a in model.actuators]
        if len({a.story for a in model.actuators}) != len(names):
            raise ActuationError(f"actuators: more than one actuator on a story ({names}); one per story allowed")
        self.model = model
        self.names: list[str] = names
        self.T = incidence_matrix(model)
        N = model.n_floors
        rows = [f - 1 for f in model.control_floors]
        self._rows = rows
        self.Tc = self.T[rows, :]
        Ec = np.zeros((N, len(rows)))
        Ec[rows, range(len(rows))] = 1.0
        rank_T = np.linalg.matrix_rank(self.T, tol=rtol * max(1.0, np.abs(self.T).max()))
        # exact with zero force on the other floors iff range(Ec) lies in range(T)
        self.exact_all_floors = bool(np.linalg.matrix_rank(np.hstack([self.T, Ec])) == rank_T)
        if self.exact_all_floors:
            self._solve = np.linalg.pinv(self.T) @ Ec  # (n_act, n_u)
        else:
            if np.linalg.matrix_rank(self.Tc) < len(rows):
                raise ActuationError(
                    f"actuators: {names} cannot produce independent forces on the control floors "
                    f"{list(model.control_floors)} (incidence matrix over the control floors has rank "
                    f"{np.linalg.matrix_rank(self.Tc)} < {len(rows)}); add actuators or change control.floors")
            self._solve = np.linalg.pinv(self.Tc)
        self.types = [a.type for a in model.actuators]
        self.limits = np.array([a.force_limit for a in model.actuators], dtype=float)
        self.pretension = np.array([a.pretension for a in model.actuators], dtype=float)
        self.cos = np.cos(np.deg2rad([a.angle_deg for a in model.actuators]))
        self.is_tendon = np.array([t == "tendon" for t in self.types], dtype=bool)
        self._any_tendon = bool(self.is_tendon.any())
        # the hot path's constants (saturate runs once per controller sample)
        self._neg_limits = -self.limits
        self._max_story: np.ndarray | None = None  # max_story_force, cached at the first clip_physical
        self._neg_max_story: np.ndarray | None = None
        t = self.is_tendon
        self._t_pre, self._t_lim, self._t_cos = self.pretension[t], self.limits[t], self.cos[t]
        self._t_two_cos = 2.0 * self._t_cos
        self._no_tensions = np.full((len(names), 2), np.nan)
        # the tendons' rows: a slice when every actuator is one (the lab models), so saturate indexes without masks
        self._t_rows: slice | np.ndarray = slice(None) if t.all() else t

    @property
    def tendon_names(self) -> list[str]:
        """Names of the tendon tensions, ``story_i.tendon_a, story_i.tendon_b`` per tendon story (model order)."""
        out = []
        for act in self.model.actuators:
            if act.type == "tendon":
                out += [f"story_{act.story}.tendon_a", f"story_{act.story}.tendon_b"]
        return out

    @property
    def max_story_force(self) -> np.ndarray:
        """Largest achievable ``|s|`` per actuator (N): ``force_limit`` for braces, ``force_limit cos theta`` for
        tendons (one tendon at its limit, the other slack)."""
        return np.where(self.is_tendon, self.limits * self.cos, self.limits)

    def _vec(self, v: np.ndarray | list[float], n: int, what: str) -> np.ndarray:
        if type(v) is not np.ndarray or v.dtype != np.float64 or v.ndim != 1:  # (the hot path's arrays are)
            v = np.asarray(v, dtype=float).reshape(-1)
        if v.shape != (n,):
            raise ActuationError(f"{what}: expected {n} values, got {v.shape[0]}")
        if not _ALL_TRUE(np.isfinite(v)):
            raise ActuationError(f"{what}: contains NaN or inf")
        return v

    def story_forces(self, u: np.ndarray | list[float]) -> np.ndarray:
        """Story forces ``s`` (N, actuator order) that produce the floor forces ``u`` (N, control-floor order)."""
        u = self._vec(u, len(self._rows), "floor forces u")
        return self._solve @ u

    def floor_forces(self, s: np.ndarray | list[float]) -> np.ndarray:
        """Floor forces on all ``N`` floors (N, floor 1 first) from story forces ``s``: ``f = T s``."""
        return self.T @ self._vec(s, len(self.names), "story forces s")

    def saturate(self, s: np.ndarray | list[float]) -> ActuatorCommand:
        """Apply brace limits and the tendon pair model to requested story forces ``s`` (N)."""
        s = self._vec(s, len(self.names), "story forces s")
        achieved = np.minimum(np.maximum(s, self._neg_limits), self.limits)  # np.clip, without its wrappers
        tensions = self._no_tensions.copy()
        if self._any_tendon:
            t = self._t_rows
            half = s[t] / self._t_two_cos
            ta = np.minimum(np.maximum(self._t_pre + half, 0.0), self._t_lim)
            tb = np.minimum(np.maximum(self._t_pre - half, 0.0), self._t_lim)
            tensions[t, 0], tensions[t, 1] = ta, tb
            achieved[t] = (ta - tb) * self._t_cos
        scale = np.maximum(1.0, np.abs(s))
        saturated = np.abs(achieved - s) > 1e-12 * scale
        return ActuatorCommand(s, achieved, tensions, saturated)

    def command(self, u: np.ndarray | list[float]) -> ActuatorCommand:
        """Map design floor forces ``u`` (control-floor order) to saturated actuator commands."""
        return self.saturate(self.story_forces(u))

    def clip_physical(self, s: np.ndarray | list[float]) -> tuple[np.ndarray, np.ndarray]:
        """Clip story forces to the achievable range ``+-max_story_force`` (N); returns ``(s_clipped, clipped)``.

        Unlike :meth:`saturate` this is idempotent; the plant uses it on commands that are already saturated.
        """
        s = self._vec(s, len(self.names), "story forces s")
        if self._max_story is None or self._neg_max_story is None:
            self._max_story = self.max_story_force
            self._neg_max_story = -self._max_story
        out = np.minimum(np.maximum(s, self._neg_max_story), self._max_story)  # np.clip, without its wrappers
        return out, out != s
