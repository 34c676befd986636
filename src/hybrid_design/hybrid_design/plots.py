"""Plots a structural engineer looks at (matplotlib, Agg backend): convergence (paper Figure 4), passive
parameters and control energy per floor (Figures 3 and 5), frequency response of T1, trade-off curve."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from hybrid_common.plant import Controller, build_plant, closed_loop, standard_plant  # noqa: E402

from .norms import sigma_max  # noqa: E402
from .results import DesignResult  # noqa: E402


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_convergence(result: DesignResult, path: Path) -> Path:
    h = [e for e in result.history if e.get("accepted", True)]
    rejected = [e for e in result.history if not e.get("accepted", True) and e.get("energy_bound") is not None]
    k = [e["iteration"] for e in h]
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax[0].plot(k, [np.sqrt(max(e["energy_bound"], 0)) for e in h], "-o", ms=3, label="H2 upper bound (accepted)")
    ax[0].plot(k, [np.sqrt(max(e["energy_true"], 0)) for e in h], "--s", ms=3, label="true H2 norm")
    if rejected:  # tried from iteration k, drawn half-way to k + 1
        ax[0].plot([e["iteration"] + 0.5 for e in rejected], [np.sqrt(max(e["energy_bound"], 0)) for e in rejected],
                   "x", color="tab:red", ms=7, label="rejected step (bound)")
    ax[0].set_ylabel("||T2||_2")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].plot(k, [e["hinf_true"] for e in h], "--s", ms=3, label="true ||T1||inf")
    ax[1].axhline(result.gamma1, color="k", lw=1, label=f"gamma1 = {result.gamma1:g}")
    ax[1].set_xlabel("iteration")
    ax[1].set_ylabel("||T1||inf")
    ax[1].legend()
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"{result.model.name}: {result.mode} design convergence")
    return _save(fig, path)


def plot_distribution(result: DesignResult, energy_per_input: list[float], path: Path) -> Path:
    m = result.model
    N = m.n_floors
    stories = np.arange(1, N + 1)
    k = np.zeros(N)
    d = np.zeros(N)
    for dev, v in zip(m.devices, result.p):
        if dev.kind == "stiffness":
            k[dev.location - 1] = v
        elif dev.kind == "damping":
            d[dev.location - 1] = v
    e = np.zeros(N)
    for f, v in zip(m.control_floors, energy_per_input):
        e[f - 1] = v
    fig, ax = plt.subplots(1, 3, figsize=(10, 4), sharey=True)
    for a, vals, title in ((ax[0], k, "added stiffness"), (ax[1], d, "added damping"),
                           (ax[2], e, f"control energy (total {sum(energy_per_input):.4g})")):
        a.barh(stories, vals, color="tab:blue")
        a.set_title(title)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("story / floor")
    ax[0].set_yticks(stories)
    fig.suptitle(f"{m.name}: {result.mode}, gamma1 = {result.gamma1:g} ({m.units} units)")
    return _save(fig, path)


def plot_frequency_response(result: DesignResult, path: Path) -> Path:
    m = result.model
    plant = build_plant(m)
    p0 = m.p_from_dict({})  # the bare structure
    zero = Controller.zero(len(m.control_floors), len(m.sensors))
    cases = [("bare", p0, zero), ("passive only (design p, K = 0)", result.p, zero),
             (f"{result.mode} (design p and K)", result.p, result.controller)]
    A0 = standard_plant(plant, p0).A
    wn = np.abs(np.linalg.eigvals(A0))
    w = np.unique(np.concatenate([np.logspace(np.log10(wn.min() / 20), np.log10(wn.max() * 20), 2000),
                                  wn, *[x + np.linspace(-0.02, 0.02, 41) * x for x in wn]]))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, p, K in cases:
        cl = closed_loop(standard_plant(plant, p), K)
        if np.max(np.linalg.eigvals(cl.A).real) >= 0:
            continue
        ax.loglog(w, sigma_max(cl.A, *cl.hinf, w), label=label)
    ax.axhline(result.gamma1, color="k", lw=1, ls="--", label=f"gamma1 = {result.gamma1:g}")
    ax.set_xlabel("frequency (rad/s)" if m.units == "SI" else "frequency (rad / normalised time)")
    ax.set_ylabel("max singular value of T1(jw)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return _save(fig, path)


def plot_tradeoff(rows: list[dict[str, Any]], path: Path, gamma1_passive_min: float | None = None) -> Path:
    g = [r["gamma1"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.semilogx(g, [r["energy_true"] for r in rows], "-o", label="true energy ||T2||2^2")
    ax.semilogx(g, [r["energy_bound"] for r in rows], "--s", label="energy bound")
    if gamma1_passive_min:
        ax.axvline(gamma1_passive_min, color="k", lw=1, ls=":", label="passive threshold")
    ax.set_xlabel("gamma1")
    ax.set_ylabel("control energy")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return _save(fig, path)


def plot_all(result: DesignResult, energy_per_input: list[float], stem: Path) -> list[Path]:
    """The three design plots, named ``<stem>_convergence.png``, ``_distribution.png``, ``_freqresp.png``."""
    return [
        plot_convergence(result, stem.with_name(stem.name + "_convergence.png")),
        plot_distribution(result, energy_per_input, stem.with_name(stem.name + "_distribution.png")),
        plot_frequency_response(result, stem.with_name(stem.name + "_freqresp.png")),
    ]
