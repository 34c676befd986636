"""Margins of a design against a brute-force search on an independent sampled simulation: the plant sampled by
scipy's cont2discrete on a step of T/8, the controller by cont2discrete at T, commands queued and applied after the
delay at the fine step, a first-order actuator integrated as part of the fine-step plant, and stability read off
the growth of the response from a random initial state."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from hybrid_common.model import load_model
from hybrid_common.plant import Controller, build_plant, standard_plant
from hybrid_design.margins import design_margins, margins_line

RATE = 500.0
T = 1.0 / RATE
SUB = 8          # fine steps per sample
N_SAMPLES = 2500


def velocity_feedback() -> tuple[object, np.ndarray, Controller]:
    """The lab building with a filtered velocity feedback (3 controller states) and a static position term."""
    model = load_model("lab-5story-si")
    a = 2 * math.pi * 20.0
    G = np.array([[1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0.5], [0, 0, 1]]) * 3000.0
    Bc = np.hstack([np.zeros((3, 5)), a * np.eye(3)])
    Dc = np.zeros((5, 8))
    Dc[:, 0] = -2e4
    return model, np.zeros(10), Controller(-a * np.eye(3), Bc, -G, Dc)


def grows(model, p, K: Controller, delay: float = 0.0, tau: float = 0.0, n_samples: int = N_SAMPLES) -> bool:
    """Brute force: simulate the sampled loop and tell whether the response grows (the peak of the last tenth of
    the run against that of the tenth before the middle, after the fast transients)."""
    sp = standard_plant(build_plant(model), p)
    n, m = sp.Bu.shape
    if tau > 0:
        A = np.block([[sp.A, sp.Bu], [np.zeros((m, n)), -np.eye(m) / tau]])
        B = np.vstack([np.zeros((n, m)), np.eye(m) / tau])
        Cy = np.hstack([sp.Cy, np.zeros((sp.Cy.shape[0], m))])
    else:
        A, B, Cy = sp.A, sp.Bu, sp.Cy
    h = T / SUB
    Phi, Gam, *_ = scipy.signal.cont2discrete((A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], m))), h)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), T, method="zoh")
    lag = int(round(delay / h))
    assert abs(lag * h - delay) < 1e-12, "the brute force needs the delay on its fine grid"
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 1e-3, A.shape[0])
    xc = np.zeros(Ad.shape[0])
    cmds: list[np.ndarray] = []
    peak = []
    for k in range(n_samples):
        y = Cy @ x
        cmds.append(Cd @ xc + Dd @ y)
        xc = Ad @ xc + Bd @ y
        for j in range(SUB):
            i = (k * SUB + j - lag) // SUB  # the newest command that has arrived at this fine step
            u = cmds[i] if i >= 0 else np.zeros(m)
            x = Phi @ x + Gam @ u
        peak.append(np.abs(x[:n]).max())
    w = n_samples // 10
    middle, last = max(peak[n_samples // 2 - w:n_samples // 2]), max(peak[-w:])
    return bool(last > middle)


@pytest.fixture(scope="module")
def design():
    model, p, K = velocity_feedback()
    return model, p, K, design_margins(model, p, K, 50.0, RATE)


def test_delay_margin_matches_brute_force(design):
    model, p, K, m = design
    assert m["sample_rate"] == RATE and m["discretisation"] == "zoh" and m["stable_nominal"]
    d = m["delay_s"]
    assert d is not None and not m["delay_s_beyond_search"] and 2 * T < d < m["delay_search_max_s"]
    h = T / SUB
    below, above = math.floor(0.93 * d / h) * h, math.ceil(1.07 * d / h) * h
    assert not grows(model, p, K, delay=below)
    assert grows(model, p, K, delay=above)
    assert m["delay_s_perf"] is not None and m["delay_s_perf"] <= d


def test_actuator_bandwidth_margin_matches_brute_force(design):
    model, p, K, m = design
    f = m["actuator_bandwidth_hz"]
    assert f is not None and f > 0
    slow = 20000  # the loop that a slow actuator destabilises grows slowly: 40 s
    assert not grows(model, p, K, tau=1.0 / (2 * math.pi * 1.07 * f), n_samples=slow)
    assert grows(model, p, K, tau=1.0 / (2 * math.pi * 0.93 * f), n_samples=slow)
    assert m["actuator_bandwidth_hz_perf"] >= f


def test_summary_keys_and_text_line(design):
    *_, m = design
    for key in ("sample_rate", "delay_s", "delay_s_perf", "actuator_bandwidth_hz", "actuator_bandwidth_hz_perf",
                "stiffness_factor", "damping_factor"):
        assert key in m
    assert "margins at 500 Hz (zoh)" in margins_line(m)


def test_stiffness_margin_of_a_loop_that_needs_stiffness():
    """A positive position feedback ``u = c q`` (a negative spring on every floor) is stable only while the
    building's stiffness matrix exceeds ``c I``: the margin is ``c / lambda_min(K)`` (a real pole through z = 1,
    independent of the sampling), and the brute force grows just below it."""
    model = load_model("lab-5story-si")
    k = 2.2e5
    K0 = k * (2 * np.eye(5) - np.eye(5, k=1) - np.eye(5, k=-1))
    K0[4, 4] = k
    c = 0.5 * np.linalg.eigvalsh(K0).min()
    Dc = np.zeros((5, 8))
    Dc[np.arange(5), np.arange(5)] = c
    K = Controller(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((5, 0)), Dc)
    m = design_margins(model, np.zeros(10), K, 1e6, RATE)
    f = m["stiffness_factor"]
    assert f == pytest.approx(0.5, rel=0.02) and not m["stiffness_factor_beyond_search"]
    from dataclasses import replace

    def at(factor: float):
        return replace(model, story_stiffness=tuple(v * factor for v in model.story_stiffness))

    assert not grows(at(1.05 * f), np.zeros(10), K)
    assert grows(at(0.95 * f), np.zeros(10), K)


def test_model_sample_rate_is_the_one_default_rate():
    """The rate the testbed runs a model at lives in the model file; the testbed config and the design tool use it."""
    from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ
    from hybrid_common.model import ModelError, model_from_dict
    from hybrid_testbed.testbed_config import load_config

    lab, paper, tall = (load_model(n) for n in ("lab-5story-si", "lu-skelton-5story", "ten-story-si"))
    assert (lab.testbed_sample_rate, paper.testbed_sample_rate) == (500.0, 25.0)
    assert tall.sample_rate is None and tall.testbed_sample_rate == DEFAULT_SAMPLE_RATE_HZ
    assert load_config("lab-5story-si").sample_rate == 500.0 and load_config("lu-skelton-5story").sample_rate == 25.0
    assert model_from_dict(lab.to_dict()).sample_rate == 500.0
    bad = dict(lab.to_dict(), sample_rate=-5)
    with pytest.raises(ModelError, match="sample_rate: must be > 0"):
        model_from_dict(bad)
    with pytest.raises(ModelError, match="sample_rat: unknown key; did you mean sample_rate"):
        model_from_dict({k if k != "sample_rate" else "sample_rat": v for k, v in lab.to_dict().items()})


def independent_hinf(model, p, K: Controller, d: int, n_freq: int = 4000) -> float:
    """``||T1||inf`` of the sampled loop with a whole-sample delay ``d``, from the transfer functions: the plant by
    cont2discrete, the delay as ``z^-d`` on the command, the loop closed per frequency (no state augmentation)."""
    sp = standard_plant(build_plant(model), p)
    h = sp.hinf
    n, m = sp.Bu.shape
    nw = h.Bw.shape[1]
    B = np.hstack([sp.Bu, h.Bw])
    Phi, G, *_ = scipy.signal.cont2discrete((sp.A, B, np.eye(n), np.zeros((n, m + nw))), T)
    Gu, Gw = G[:, :m], G[:, m:]
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), T, method="zoh")
    peak = 0.0
    for theta in np.linspace(1e-4, math.pi, n_freq):
        z = np.exp(1j * theta)
        Kz = Dd + (Cd @ np.linalg.solve(z * np.eye(Ad.shape[0]) - Ad, Bd) if Ad.size else 0.0)
        R = np.linalg.inv(z * np.eye(n) - Phi)
        delay = z ** (-d)
        # U = Kz (Cy X + Dyw W), X = R (Gu delay U + Gw W)
        L = np.eye(m) - Kz @ sp.Cy @ R @ Gu * delay
        U = np.linalg.solve(L, Kz @ (sp.Cy @ R @ Gw + h.Dyw))
        X = R @ (Gu * delay @ U + Gw)
        T1 = h.Cz @ X + h.Dzu @ U * delay + h.Dzw
        peak = max(peak, float(np.linalg.norm(T1, 2)))
    return peak


def test_perf_delay_margin_against_transfer_functions(design):
    """The delay margin of ``||T1||inf <= 1.1 gamma1`` brackets where the independently computed norm crosses."""
    from hybrid_design.margins import PERF_TOLERANCE

    model, p, K, _ = design
    gamma1 = 10.0  # the norm is 10.0 with 10 samples of delay and 14.5 with 11 (from the transfer functions)
    m = design_margins(model, p, K, gamma1, RATE)
    limit = (1 + PERF_TOLERANCE) * gamma1
    d_perf = m["delay_s_perf"] / T  # in samples
    below, above = math.floor(d_perf), math.ceil(d_perf + 1e-9)
    assert 0 < below and above * T < m["delay_s"]
    assert independent_hinf(model, p, K, below) <= limit * 1.001
    assert independent_hinf(model, p, K, above) > limit
    assert m["hinf_sampled"] == pytest.approx(independent_hinf(model, p, K, 0), rel=2e-3)


def test_passive_design_has_every_margin_beyond_the_search():
    """``K = 0``: the loop is the open building, stable whatever the delay, actuator or stiffness; its norm does
    not depend on them either (the known answer, no search needed to tell)."""
    model = load_model("lab-5story-si")
    m = design_margins(model, model.p_upper * 0.5, Controller.zero(5, 8), 1000.0, RATE)
    assert m["delay_s"] == m["delay_s_perf"] == m["delay_search_max_s"]
    assert m["delay_s_beyond_search"] and m["delay_s_perf_beyond_search"]
    assert m["actuator_bandwidth_hz"] == m["actuator_bandwidth_hz_perf"] == 0.0
    assert m["stiffness_factor_beyond_search"] and m["damping_factor"] == 0.0
    assert "delay >0.064 s" in margins_line(m) and "actuator bandwidth any" in margins_line(m)
