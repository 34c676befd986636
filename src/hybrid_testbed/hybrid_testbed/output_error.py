"""Output-error fit of the building's physical parameters to a record (ROS-free).

The fitted parameters (``identification_model.parameter_layout``) enter as ``theta_j = ln(value_j / nominal_j)``,
started at the NOMINAL model (``theta = 0``).  For ``theta`` the model's exact sampled response ``yhat(theta)`` to
the record's measured ground acceleration and forces is compared with the measured channels ``y``; the residual

    r(theta) = (y - yhat(theta)) / s_c           (samples of the fit part, every channel c, s_c = RMS of y_c)

plus weak prior rows ``w theta`` (``w = PRIOR_WEIGHT = 1e-3``) that keep directions the record cannot see at the
nominal model instead of letting them drift (against a data column of norm ``|J_j|``, about ``sqrt(m)`` for ``m``
residuals, they move a parameter by ``(w / |J_j|)^2 theta_j``: nothing, for an excited record), is minimised by
:func:`scipy.optimize.least_squares` (Levenberg-Marquardt of MINPACK, forward-difference Jacobian; the log scaling
keeps every value positive).  From far off (15 % in stiffness) the simulated response drifts out of phase with the
measured one within a few periods, so the fit is first made on the first 5 % and 20 % of the record, each started
where the last ended (a continuation: a short window has too little phase drift to fall into a wrong minimum),
then on the whole fit part.  Not an equation-error fit: the noise is on the outputs only, so the estimate is
consistent.

* **Uncertainty** (linearised): ``Cov(theta) = sigma^2 (J'J)^-1`` with ``sigma^2 = |r|^2 / (m - n_par)`` at the
  optimum; a value's standard deviation is ``value * sqrt(Cov_jj)`` (first order in ``theta``).  Directions of
  ``J'J`` with an eigenvalue below ``1e-12`` of the largest carry no information: a parameter with a component
  there gets an infinite standard deviation.
* **Residual bootstrap** (the noise-resampling check): ``B`` records ``yhat(theta*) + r*`` with the residual rows
  ``r*`` drawn with replacement (all channels of a sample together), each refitted from ``theta*``; the standard
  deviation of the refitted values.
* **Fit quality**: NRMSE ``|y_c - yhat_c| / |y_c - mean(y_c)|`` per channel on the held-out final part of the
  record (simulated through the whole record, fitted on the first part only), for the fitted and the nominal model.
* **Masses** without applied forces: the common scale of all parameters is not identifiable; the result is moved
  along that direction (exactly: the response does not change) to the nominal masses' geometric mean.
* **Identifiability**: warnings for a record without excitation, for an ill-conditioned ``J'J`` (naming the
  parameters of the weakest direction) and for a parameter whose relative standard deviation exceeds 25 %.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
from hybrid_common.model import BuildingModel

from .identification_model import (
    PhysicalParameter,
    model_with,
    parameter_layout,
    simulate_record,
)
from .identification_record import IdentificationRecord

#: weight of the prior rows ``w theta`` at the nominal model: they hold a direction the record does not see (no
#: excitation; the common scale of masses, stiffness and damping) at the nominal instead of letting it drift; against
#: the data of any excited record their pull is negligible.  The reported uncertainty comes from the data alone.
PRIOR_WEIGHT = 1e-3
#: fractions of the fit part fitted first, in turn, each started where the last ended (then the whole fit part)
CONTINUATION = (0.05, 0.2)
#: fewest samples of a continuation window
MIN_WINDOW = 200
#: condition number of the column-normalised Jacobian above which the fit warns (``J'J``: its square)
CONDITION_LIMIT = 1e6
#: relative standard deviation above which a parameter is reported as not identifiable
RELATIVE_SIGMA_LIMIT = 0.25
MASS_CAVEAT = ("masses fitted: with ground excitation alone, scaling every mass, stiffness and damping by one factor "
               "leaves the response unchanged, so only their ratios are identifiable (the masses are then scaled to "
               "the nominal masses' geometric mean, and the uncertainties hold for the ratios only); absolute masses "
               "need a measured applied force (an actuator force) in the record")


@dataclass
class OutputErrorFit:
    """The result of :func:`fit_output_error` (values in model units: N/m, N s/m, kg)."""

    parameters: list[PhysicalParameter]
    values: np.ndarray
    sigma: np.ndarray
    sigma_bootstrap: np.ndarray | None
    model: BuildingModel
    fit_samples: int
    held_out_samples: int
    nrmse: dict[str, float]
    nrmse_nominal: dict[str, float]
    condition_number: float
    evaluations: int
    seconds: float
    warnings: list[str] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def nominal(self) -> np.ndarray:
        return np.array([p.nominal for p in self.parameters])


def _nrmse(y: np.ndarray, yhat: np.ndarray) -> np.ndarray:
    den = np.linalg.norm(y - y.mean(axis=0), axis=0)
    num = np.linalg.norm(y - yhat, axis=0)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)


class _Problem:
    """Residuals of one record: measured ``y`` (stacked channels), scales, the fit rows."""

    def __init__(self, model: BuildingModel, params: list[PhysicalParameter], rec: IdentificationRecord,
                 n_fit: int) -> None:
        self.model, self.params, self.rec, self.n_fit = model, params, rec, n_fit
        self.nominal = np.array([p.nominal for p in params])
        self.y = rec.stacked_outputs()
        rms = np.sqrt(np.mean(self.y[:n_fit] ** 2, axis=0))
        self.scale = np.where(rms > 0, rms, 1.0)
        self.evaluations = 0

    def values(self, theta: np.ndarray) -> np.ndarray:
        return self.nominal * np.exp(theta)

    def response(self, theta: np.ndarray) -> np.ndarray:
        sim = simulate_record(model_with(self.model, self.params, self.values(theta)), self.rec)
        return np.hstack([sim[c] for c in self.rec.outputs])

    def residual(self, theta: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
        """The data residual, then the weak prior rows ``PRIOR_WEIGHT * theta`` (last ``n_par`` entries)."""
        self.evaluations += 1
        y = self.y if y is None else y
        data = ((y[:self.n_fit] - self.response(theta)[:self.n_fit]) / self.scale).ravel()
        return np.concatenate([data, PRIOR_WEIGHT * theta])

    def solve(self, theta0: np.ndarray, y: np.ndarray | None = None, xtol: float = 1e-9
              ) -> scipy.optimize.OptimizeResult:
        """Levenberg-Marquardt from ``theta0``; ``xtol`` is the relative step at which it stops (on ``theta``: a
        relative change of the values)."""
        return scipy.optimize.least_squares(
            self.residual, theta0, args=(y,), jac="2-point", method="lm", x_scale=1.0, xtol=xtol, ftol=1e-10,
            gtol=1e-10)


def _covariance(J: np.ndarray, sigma2: float) -> tuple[np.ndarray, float, np.ndarray]:
    """``(std of theta, condition number of the column-normalised J, its weakest right singular vector)``, all
    from the small ``J'J`` (``cond(J_n) = sqrt(cond(J_n' J_n))``)."""
    JtJ = J.T @ J
    n = JtJ.shape[0]
    w, V = np.linalg.eigh(JtJ)
    if w[-1] <= 0:
        return np.full(n, np.inf), np.inf, np.ones(n)  # no direction is seen
    keep = w > 1e-12 * w[-1]
    var = (V[:, keep] ** 2 / w[keep]).sum(axis=1) * sigma2
    blind = (np.abs(V[:, ~keep]) > 1e-3).any(axis=1) if (~keep).any() else np.zeros(n, dtype=bool)
    std = np.where(blind, np.inf, np.sqrt(var))
    norms = np.sqrt(np.diag(JtJ))
    if np.any(norms == 0):
        return std, np.inf, (norms == 0).astype(float)
    wn, Vn = np.linalg.eigh(JtJ / np.outer(norms, norms))
    cond = float(np.sqrt(wn[-1] / wn[0])) if wn[0] > 0 else np.inf
    return std, cond, Vn[:, 0]


def _hold_mass_scale(theta: np.ndarray, params: list[PhysicalParameter]) -> np.ndarray:
    """``theta`` moved along the direction the response does not depend on without applied forces (every mass,
    stiffness and damping times one factor, ``theta + c``) so that the masses' geometric mean is the nominal one's."""
    masses = [j for j, p in enumerate(params) if p.kind == "mass"]
    return theta - float(np.mean(theta[masses]))


def fit_output_error(model: BuildingModel, rec: IdentificationRecord, kinds: tuple[str, ...] = ("stiffness",
                     "damping"), held_out: float = 0.2, bootstrap: int = 10, seed: int = 0) -> OutputErrorFit:
    """Fit ``kinds`` of ``model``'s bare building to ``rec`` (see the module docstring).

    ``held_out``: the final fraction of the record kept out of the fit for the NRMSE (0 <= held_out < 0.9);
    ``bootstrap``: number of residual-bootstrap refits (0: none, else at least 2); ``seed`` of the resampling.
    """
    if not 0.0 <= held_out < 0.9:
        raise ValueError(f"held_out: must be in [0, 0.9), got {held_out!r}")
    if bootstrap < 0 or bootstrap == 1:
        raise ValueError(f"bootstrap: must be 0 (none) or at least 2 refits, got {bootstrap!r}")
    start = time.perf_counter()
    params = parameter_layout(model, kinds)
    n_fit = int(round(rec.n_samples * (1.0 - held_out)))
    prob = _Problem(model, params, rec, n_fit)
    warnings: list[str] = []
    forces = np.abs(rec.floor_forces).max() if rec.floor_forces.size else 0.0
    if not np.abs(rec.a_g).max() > 0 and not forces > 0:
        warnings.append("no excitation: the record's ground acceleration and forces are all zero; no parameter "
                        "is identifiable from it")
    if "mass" in kinds:
        warnings.append(MASS_CAVEAT)
    theta0 = np.zeros(len(params))
    for fraction in CONTINUATION:  # growing windows: a short one has little phase drift to get lost in
        n_window = int(n_fit * fraction)
        if n_window >= MIN_WINDOW:
            stage = _Problem(model, params, rec.head(n_window), n_window)
            theta0 = stage.solve(theta0).x
            prob.evaluations += stage.evaluations
    res = prob.solve(theta0)
    scale_free = "mass" in kinds and not forces > 0
    theta = _hold_mass_scale(res.x, params) if scale_free else res.x
    n_par = len(params)
    data_fun, data_jac = res.fun[:-n_par], res.jac[:-n_par]  # the uncertainty from the data alone, not the prior
    sigma2 = float(data_fun @ data_fun) / max(data_fun.size - n_par, 1)
    std_theta, cond, weak = _covariance(data_jac, sigma2)
    values = prob.values(theta)
    names = [p.name for p in params]
    if cond > CONDITION_LIMIT:
        worst = [names[j] for j in np.argsort(-np.abs(weak))[:3] if abs(weak[j]) > 0.1]
        warnings.append(f"ill-conditioned fit: condition number of the normalised Jacobian {cond:.3g} > "
                        f"{CONDITION_LIMIT:g}; the record does not separate {', '.join(worst)}")
    rel = std_theta  # std of ln(value): the relative standard deviation to first order
    for j, name in enumerate(names):
        if not rel[j] <= RELATIVE_SIGMA_LIMIT:
            warnings.append(f"{name}: not identifiable from this record (relative standard deviation "
                            f"{rel[j]:.3g} > {RELATIVE_SIGMA_LIMIT:g})")
    sigma_boot = None
    if bootstrap > 0:
        yhat = prob.response(theta)
        resid = prob.y - yhat
        rng = np.random.default_rng([int(seed), 17])
        thetas = []
        for _ in range(bootstrap):
            rows = rng.integers(0, n_fit, n_fit)
            yb = yhat.copy()
            yb[:n_fit] += resid[rows]
            th = prob.solve(theta, yb, xtol=1e-5).x  # steps below 1e-5 relative: well below any sigma
            thetas.append(_hold_mass_scale(th, params) if scale_free else th)
        sigma_boot = values * np.std(np.array(thetas), axis=0, ddof=1)
    identified = model_with(model, params, values)
    channels = rec.channel_names()
    tail = slice(n_fit, None) if n_fit < rec.n_samples else slice(None)
    nr = _nrmse(prob.y[tail], prob.response(theta)[tail])
    nr0 = _nrmse(prob.y[tail], prob.response(np.zeros(len(params)))[tail])
    return OutputErrorFit(
        parameters=params, values=values, sigma=values * std_theta, sigma_bootstrap=sigma_boot, model=identified,
        fit_samples=n_fit, held_out_samples=rec.n_samples - n_fit,
        nrmse=dict(zip(channels, map(float, nr))), nrmse_nominal=dict(zip(channels, map(float, nr0))),
        condition_number=cond, evaluations=prob.evaluations, seconds=time.perf_counter() - start,
        warnings=warnings)

