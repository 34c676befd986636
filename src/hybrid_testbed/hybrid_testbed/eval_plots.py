"""Figures of an evaluation: time histories, peak profiles along the height and the criteria table (Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hybrid_common.model import BuildingModel

from .eval_criteria import CRITERIA, CRITERION_NAMES, story_heights
from .eval_simulation import SimResult
from .evaluation import Evaluation

_ORDER = ("uncontrolled", "passive", "active", "hybrid")
_STYLE = {"uncontrolled": dict(color="0.55", lw=0.9), "passive": dict(color="tab:blue", lw=0.9),
          "active": dict(color="tab:green", lw=0.9), "hybrid": dict(color="tab:red", lw=1.1)}


def _plt():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _units(model: BuildingModel) -> dict[str, str]:
    if model.units == "SI":
        return {"disp": "m", "acc": "m/s$^2$", "force": "N", "time": "s"}
    return {"disp": "-", "acc": "-", "force": "-", "time": "s (normalised)"}


def _drifts(r: SimResult) -> np.ndarray:
    return np.diff(np.hstack([np.zeros((r.q.shape[0], 1)), r.q]), axis=1)


def plot_time_histories(hist: dict[str, SimResult], model: BuildingModel, path: Path, title: str = "",
                        which: tuple[str, ...] = ("uncontrolled", "passive", "hybrid")) -> Path:
    """Top-floor displacement, story-1 and peak-story drift, top absolute acceleration and actuator force."""
    plt = _plt()
    u = _units(model)
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    for name in [n for n in _ORDER if n in hist and n in which]:
        r = hist[name]
        if not r.stable:
            continue
        d = _drifts(r)
        i = int(np.argmax(np.max(np.abs(d), axis=0)))
        axes[0].plot(r.t, r.q[:, -1], label=name, **_STYLE[name])
        axes[1].plot(r.t, d[:, i], label=f"{name} (story {i + 1})", **_STYLE[name])
        axes[2].plot(r.t, r.abs_acc[:, -1], label=name, **_STYLE[name])
        if r.s.size:
            axes[3].plot(r.t, r.s[:, 0], label=f"{name} story 1", **_STYLE[name])
    axes[0].set_ylabel(f"top floor disp. [{u['disp']}]")
    axes[1].set_ylabel(f"drift, worst story [{u['disp']}]")
    axes[2].set_ylabel(f"top abs. accel. [{u['acc']}]")
    axes[3].set_ylabel(f"actuator force [{u['force']}]")
    axes[3].set_xlabel(f"time [{u['time']}]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title or f"{model.name}: time histories")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_peak_profiles(hist: dict[str, SimResult], model: BuildingModel, path: Path, title: str = "") -> Path:
    """Peak drift ratio, peak absolute acceleration and peak displacement of every floor/story vs height."""
    plt = _plt()
    u = _units(model)
    h = story_heights(model)
    floors = np.arange(1, model.n_floors + 1)
    fig, axes = plt.subplots(1, 3, figsize=(10, 4.5), sharey=True)
    for name in [n for n in _ORDER if n in hist]:
        r = hist[name]
        if not r.stable:
            continue
        axes[0].plot(np.max(np.abs(_drifts(r)), axis=0) / h, floors, marker="o", label=name, **_STYLE[name])
        axes[1].plot(np.max(np.abs(r.abs_acc), axis=0), floors, marker="o", label=name, **_STYLE[name])
        axes[2].plot(np.max(np.abs(r.q), axis=0), floors, marker="o", label=name, **_STYLE[name])
    axes[0].set_xlabel("peak drift ratio [-]")
    axes[1].set_xlabel(f"peak abs. acceleration [{u['acc']}]")
    axes[2].set_xlabel(f"peak displacement [{u['disp']}]")
    axes[0].set_ylabel("floor / story")
    axes[0].set_yticks(floors)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[2].legend(fontsize=8)
    fig.suptitle(title or f"{model.name}: peak response along the height")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_table(ev: Evaluation, path: Path) -> Path:
    """The criteria table (and the robustness table, if any) as a figure."""
    plt = _plt()
    tables = [("nominal: worst over records x scales", ev.table, [*CRITERIA, "hinf"])]
    if ev.robust_table:
        tables.append((f"robustness: {ev.config['perturbations']} draws, k and d x (1 +- "
                       f"{ev.config['perturbation_size']:g})", ev.robust_table,
                       [*CRITERIA, "hinf_worst", "hinf_ratio"]))
    fig, axes = plt.subplots(len(tables), 1, figsize=(12, 1.4 + 0.45 * sum(len(t[1]) + 2 for t in tables)))
    axes = np.atleast_1d(axes)
    for ax, (title, rows, cols) in zip(axes, tables):
        ax.axis("off")
        cells = [[f"{r[c]:.4g}" for c in cols] for r in rows]
        tb = ax.table(cellText=cells, rowLabels=[r["design"] for r in rows],
                      colLabels=[c if c not in CRITERION_NAMES else f"{c}\n{CRITERION_NAMES[c]}" for c in cols],
                      loc="center", cellLoc="center")
        tb.auto_set_font_size(False)
        tb.set_fontsize(7)
        tb.scale(1.0, 1.8)
        ax.set_title(title, fontsize=9)
    fig.suptitle(f"{ev.model}: {ev.config['records']} at scales {ev.config['scales']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_evaluation(ev: Evaluation, hist: dict[str, SimResult], model: BuildingModel, out: Path,
                    record: str = "") -> list[Path]:
    """All evaluation figures into ``out``: ``time_histories.png``, ``peak_profiles.png``, ``table.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f" under {record}" if record else ""
    return [plot_time_histories(hist, model, out / "time_histories.png", f"{model.name}: time histories{tag}"),
            plot_peak_profiles(hist, model, out / "peak_profiles.png", f"{model.name}: peak profiles{tag}"),
            plot_table(ev, out / "table.png")]
