"""Validation of a continuous controller ``K`` before it is run digitally (ROS-free).

The signals, units and the discretisation of ``K`` are those of :mod:`hybrid_common.discretisation`
(``y`` the measured signals in model order, ``u`` the equivalent floor forces, times in s).

With an actuator model and a transport delay (:class:`PlantContext` ``actuator`` / ``delay``: the node's
``actuator_*`` and ``transport_delay`` parameters or its ``evaluation_model``) the sampled closed loop is also
checked with them (:func:`hybrid_common.sampled_loop.sampled_loop`: exact, the delay as a discrete-time
augmentation), and an unstable one is refused naming the margin it misses (``delay_s`` or
``actuator_bandwidth_hz``, the keys of the design summary's ``margins``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hybrid_common.discretisation import DiscreteSystem, check_method, check_period, discretise, sampled_closed_loop
from hybrid_common.evaluation_model import ActuatorSpec, load_evaluation_model
from hybrid_common.model import BuildingModel, ModelError
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant
from hybrid_common.sampled_loop import IDEAL_ACTUATOR, largest_stable_delay, loop_radius


@dataclass(frozen=True)
class Validation:
    """Outcome of :func:`validate_controller`: ``ok``, a human-readable ``reason`` and numeric ``info``.

    ``info`` keys: ``continuous_cl_max_real`` (largest real part of the continuous closed-loop poles, 1/s),
    ``sampled_cl_spectral_radius``, ``controller_stable`` (the controller's own ``Ac`` Hurwitz; information
    only, an optimal controller may be unstable), ``controller_max_real`` (1/s), ``nyquist_ratio``
    (fastest continuous closed-loop pole magnitude times ``T/pi``; close to or above 1 means the rate is
    too slow for that pole).
    """

    ok: bool
    reason: str
    info: dict[str, Any] = field(default_factory=dict)
    discrete: DiscreteSystem | None = None


def _as_matrix(value: Any, name: str) -> np.ndarray:
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a numeric matrix") from None
    if M.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D matrix, got {M.ndim} dimension(s)")
    return M


class PlantContext:
    """The model at the design's passive parameters ``p``: standard plant used to validate controllers; with the
    ``actuator`` dynamics (the same on every actuator) and the transport ``delay`` (s) of the commands the sampled
    loop is checked with (ideal and 0: none)."""

    def __init__(self, model: BuildingModel, p: np.ndarray, actuator: ActuatorSpec = IDEAL_ACTUATOR,
                 delay: float = 0.0) -> None:
        self.model = model
        self.p = np.asarray(p, dtype=float)
        self.sp = standard_plant(build_plant(model), self.p)
        self.actuator = actuator
        self.delay = float(delay)

    @property
    def ny(self) -> int:
        return len(self.model.sensor_names)

    @property
    def nu(self) -> int:
        return len(self.model.input_names)


def actuator_and_delay(tau: float = 0.0, omega_n: float = 0.0, zeta: float = 0.0, delay: float = 0.0,
                       evaluation_model: str = "") -> tuple[ActuatorSpec, float]:
    """The actuator model and transport delay (s) a controller is validated with, from the node's parameters
    ``actuator_tau`` (s), ``actuator_omega_n`` (rad/s), ``actuator_zeta``, ``transport_delay`` (s) or its
    ``evaluation_model`` (its ``actuators`` and ``delay``; not with the others).  Raises ``ValueError`` naming the
    parameter."""
    given = [n for n, v in (("actuator_tau", tau), ("actuator_omega_n", omega_n), ("actuator_zeta", zeta),
                            ("transport_delay", delay)) if v]
    if evaluation_model:
        if given:
            raise ValueError(f"evaluation_model: gives the actuators and the delay; not with {given}")
        try:
            ev = load_evaluation_model(evaluation_model)
        except ModelError as exc:
            raise ValueError(f"evaluation_model: {exc}") from None
        return ev.actuators, ev.delay
    for name, v in (("actuator_tau", tau), ("actuator_omega_n", omega_n), ("actuator_zeta", zeta),
                    ("transport_delay", delay)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    if tau and omega_n:
        raise ValueError("actuator_tau, actuator_omega_n: give a first-order (actuator_tau) or a second-order "
                         "(actuator_omega_n, actuator_zeta) actuator, not both")
    if bool(omega_n) != bool(zeta):
        raise ValueError("actuator_omega_n, actuator_zeta: a second-order actuator needs both (> 0)")
    return ActuatorSpec(tau=float(tau), omega_n=float(omega_n), zeta=float(zeta)), float(delay)


def describe_actuator(a: ActuatorSpec) -> str:
    """``ideal actuators``, ``first-order actuators of 30 Hz (tau 5.3 ms)`` or ``second-order ... (zeta ..)``."""
    if a.order == 1:
        return f"first-order actuators of {1.0 / (2.0 * math.pi * a.tau):.3g} Hz (tau {a.tau * 1e3:.3g} ms)"
    if a.order == 2:
        return f"second-order actuators of {a.omega_n / (2.0 * math.pi):.3g} Hz (zeta {a.zeta:.3g})"
    return "ideal actuators"


def _actuated_check(plant: PlantContext, Kd: DiscreteSystem, info: dict[str, Any]) -> str | None:
    """Why the sampled loop with the plant's actuators and delay is refused (None: it is stable); the margin it
    misses: ``actuator_bandwidth_hz`` when the actuators alone make it unstable, else ``delay_s`` with the largest
    delay these actuators stand."""
    a, delay = plant.actuator, plant.delay
    rho = loop_radius(plant.sp, Kd, delay, a)
    info["actuated_cl_spectral_radius"] = rho
    if rho < 1.0:
        return None
    what = f"{describe_actuator(a)} and a {delay * 1e3:.3g} ms transport delay"
    head = f"sampled closed loop with {what} is unstable (spectral radius {rho:.6g} >= 1): "
    if a.order and not loop_radius(plant.sp, Kd, 0.0, a) < 1.0:
        info["misses"] = "actuator_bandwidth_hz"
        return head + ("it misses the actuator bandwidth margin (actuator_bandwidth_hz): unstable with these "
                       "actuators even without delay")
    stands = largest_stable_delay(plant.sp, Kd, delay, a)
    info["misses"] = "delay_s"
    info["largest_stable_delay_s"] = stands
    return head + (f"it misses the delay margin (delay_s): with {describe_actuator(a)} it stands "
                   f"{0.0 if stands is None else stands * 1e3:.3g} ms of transport delay, {delay * 1e3:.3g} ms given")


def validate_controller(K: Controller, plant: PlantContext, T: float, method: str = "zoh",
                        inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                        stability_margin: float = 0.0, require_stable_controller: bool = False) -> Validation:
    """Check a continuous controller ``K`` before it is run digitally at period ``T`` (s) with ``method``.

    Hard checks (any failure gives ``ok=False`` and the reason): ``T`` and ``method`` valid; matrices 2-D
    and finite; shapes ``Ac (nc, nc)``, ``Bc (nc, ny)``, ``Cc (nu, nc)``, ``Dc (nu, ny)`` with ``ny`` / ``nu``
    the model's sensor / input counts; ``inputs`` / ``outputs`` (if given) equal the model's sensor and input
    names; the continuous closed loop with the model at ``p`` is stable (``hybrid_common.plant.closed_loop``;
    largest real part below ``-stability_margin``); the sampled closed loop (ZOH plant at ``T`` with the
    discretised controller) has spectral radius < 1, and so has the one with the plant's actuator model and
    transport delay if it has them (``info['actuated_cl_spectral_radius']``; refused naming the margin it
    misses, ``info['misses']``).  The controller's own stability is reported in ``info`` only (an optimal
    H2/H-infinity controller may itself be unstable).
    """
    info: dict[str, Any] = {}
    stability_margin = abs(float(stability_margin))
    try:
        method = check_method(method)
        T = check_period(T)
    except ValueError as exc:
        return Validation(False, str(exc), info)
    model = plant.model
    if inputs is not None and list(inputs) != model.sensor_names:
        return Validation(False, f"controller inputs {list(inputs)} differ from the model's sensors "
                                 f"{model.sensor_names}", info)
    if outputs is not None and list(outputs) != model.input_names:
        return Validation(False, f"controller outputs {list(outputs)} differ from the model's inputs "
                                 f"{model.input_names}", info)
    try:
        Ac, Bc, Cc, Dc = (_as_matrix(getattr(K, k), k) for k in ("Ac", "Bc", "Cc", "Dc"))
    except ValueError as exc:
        return Validation(False, str(exc), info)
    for name, M in (("Ac", Ac), ("Bc", Bc), ("Cc", Cc), ("Dc", Dc)):
        if not np.all(np.isfinite(M)):
            return Validation(False, f"{name}: contains NaN or inf", info)
    ny, nu, nc = plant.ny, plant.nu, Ac.shape[0]
    expected = {"Ac": (nc, nc), "Bc": (nc, ny), "Cc": (nu, nc), "Dc": (nu, ny)}
    for name, M in (("Dc", Dc), ("Ac", Ac), ("Bc", Bc), ("Cc", Cc)):
        if M.shape != expected[name]:
            return Validation(False, f"{name}: shape {M.shape} but {expected[name]} expected "
                                     f"(ny={ny} sensors {model.sensor_names}, nu={nu} inputs "
                                     f"{model.input_names}, nc={nc} controller states)", info)
    K = Controller(Ac, Bc, Cc, Dc)
    ctrl_max_real = float(np.max(np.linalg.eigvals(Ac).real)) if nc else -math.inf
    info["controller_stable"] = bool(ctrl_max_real < 0)
    info["controller_max_real"] = ctrl_max_real
    if require_stable_controller and not info["controller_stable"]:
        return Validation(False, f"the controller itself is unstable (largest pole real part {ctrl_max_real:.6g} 1/s): "
                                 "it would diverge whenever the loop opens (set require_stable_controller false to "
                                 "allow it)", info)
    try:
        cl = closed_loop(plant.sp, K)
    except ValueError as exc:
        return Validation(False, str(exc), info)
    eig_c = np.linalg.eigvals(cl.A)
    max_real = float(np.max(eig_c.real))
    info["continuous_cl_max_real"] = max_real
    info["nyquist_ratio"] = float(np.max(np.abs(eig_c)) * T / math.pi)
    if not max_real < -stability_margin:
        return Validation(False, f"continuous closed loop with the model at the design's p is unstable: largest "
                                 f"pole real part {max_real:.6g} 1/s (must be below {0.0 - stability_margin:g})", info)
    try:
        Kd = discretise(K, T, method)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return Validation(False, f"discretisation ({method}, T={T:g} s) failed: {exc}", info)
    if not all(np.all(np.isfinite(M)) for M in (Kd.Ad, Kd.Bd, Kd.Cd, Kd.Dd)):
        return Validation(False, f"discretisation ({method}, T={T:g} s) gave non-finite matrices", info)
    rho = float(np.max(np.abs(np.linalg.eigvals(sampled_closed_loop(plant.sp, Kd)))))
    info["sampled_cl_spectral_radius"] = rho
    if not rho < 1.0:
        return Validation(False, f"sampled closed loop ({method}, T={T:g} s) is unstable: spectral radius "
                                 f"{rho:.6g} >= 1 (sample faster or use another discretisation)", info, Kd)
    if plant.actuator.order or plant.delay > 0:
        refused = _actuated_check(plant, Kd, info)
        if refused is not None:
            return Validation(False, refused, info, Kd)
    stable_txt = "stable" if info["controller_stable"] else "unstable (allowed)"
    return Validation(True, f"ok: continuous closed loop max Re {max_real:.4g} 1/s, sampled closed loop "
                            f"spectral radius {rho:.6f}, controller itself {stable_txt}", info, Kd)


def _same_controller(a: Controller, b: Controller) -> bool:
    return all(np.shape(getattr(a, k)) == np.shape(getattr(b, k)) and np.array_equal(getattr(a, k), getattr(b, k))
               for k in ("Ac", "Bc", "Cc", "Dc"))


def design_change_refusal(model: BuildingModel, K_new: Controller, p_new: np.ndarray, K_old: Controller,
                          p_old: np.ndarray, running_id: str, running_fingerprint: str, new_id: str | None,
                          fingerprint: str | None) -> str | None:
    """Why a runtime change of the design in force is refused (``None``: it may go on to the validation).

    ``K_new``/``p_new`` (model units) are what the change leaves in force, ``K_old``/``p_old`` what runs;
    ``new_id`` / ``fingerprint`` the ``design_id`` / ``design_fingerprint`` given with it (``None``: not given).
    A new ``K`` that is all zero (``Cc = Dc = 0``: it never commands a force) is refused -- disarm to stop the
    force.  A new ``K`` or ``p`` needs a ``design_id`` other than the running one (else the status and every record
    would name the wrong design) and the fingerprint of this model and ``p_new`` with ``K_new``
    (:func:`hybrid_common.controller_params.design_fingerprint`): a design made for another model or another ``p``
    is refused.  Without a new ``K`` or ``p`` neither the id nor the fingerprint can change (a rename of the
    running design is refused).
    """
    from hybrid_common.controller_params import design_fingerprint

    k_changed = not _same_controller(K_new, K_old)
    if not k_changed and np.array_equal(p_new, p_old):
        if new_id is not None and new_id != running_id:
            return (f"design_id {new_id!r}: the running design is {running_id!r}; the id changes only with a new "
                    "K or p")
        if fingerprint is not None and fingerprint != running_fingerprint:
            return (f"design_fingerprint {fingerprint!r}: the running design's is {running_fingerprint!r}; it "
                    "changes only with a new K or p")
        return None
    if k_changed and not (np.any(K_new.Cc) or np.any(K_new.Dc)):
        return "K is all zero (Cc = 0 and Dc = 0: it never commands a force); to stop the force, disarm"
    if not new_id or new_id == running_id:
        return (f"a new K or p needs its own design_id (given {new_id!r}, running {running_id!r}): else the status "
                "and the records name the wrong design")
    expected = design_fingerprint(model.name, model.p_to_dict(p_new), K_new)
    if fingerprint != expected:
        return (f"design_fingerprint {fingerprint!r} is not the one of model {model.name} at the p in force with "
                f"this K ({expected}): a design for another model or p")
    return None
