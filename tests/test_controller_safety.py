"""ROS-free tests of the controller's safety (issue 8): plausibility, fault recovery, saturation fed back.

References are independent of the code under test: the design discretised with ``scipy.signal.cont2discrete``
and stepped by hand, the saturation of the lu-skelton/lab actuators written out (tendon pair at 30 deg, pretension
1 kN, limit 2 kN), peak gains from python-control's frequency response of the standard plant, the
back-calculation gain from ``scipy.linalg.solve_discrete_are``.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.optimize as sopt
import scipy.signal as ssig
from active_controller.core import ControlCore
from active_controller.plausibility import derive_limits, story_force_capacity
from active_controller.validation import PlantContext
from hybrid_common.actuation import ActuatorMap
from hybrid_common.constants import G_STD
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from hybrid_design.synthesis import solve_step_a

RATE = 500.0
T = 1.0 / RATE
COS30 = np.cos(np.deg2rad(30.0))


@pytest.fixture(scope="module")
def lab() -> tuple[PlantContext, Controller]:
    ctx = PlantContext(load_model("lab-5story-si"), np.zeros(10))
    return ctx, solve_step_a(ctx.sp, 50.0).controller


def _achieved(u: np.ndarray) -> np.ndarray:
    """Story forces of the lab tendons for floor forces u (one actuator per story: s = cumulative from the roof)."""
    s = np.cumsum(u[::-1])[::-1]
    ta = np.clip(1000.0 + s / (2 * COS30), 0.0, 2000.0)
    tb = np.clip(1000.0 - s / (2 * COS30), 0.0, 2000.0)
    return (ta - tb) * COS30


def _core(ctx: PlantContext, K: Controller, plausible: bool = True, anti_windup: bool = True) -> ControlCore:
    model = ctx.model
    amap = ActuatorMap(model)
    inv = 1.0 / story_force_capacity(model, ctx.p, amap.max_story_force)
    limits = derive_limits(model, ctx.p, 2 * G_STD) if plausible else None
    return ControlCore(ctx, K, T, stale_timeout=1.0, actuator_map=amap.command, limits=limits,
                       feedback=lambda c: (amap.Tc @ c.achieved, float(np.max(np.abs(c.requested) * inv))),
                       anti_windup=anti_windup)


class Reference:
    """The design discretised by scipy (ZOH) and stepped by hand, optionally with back-calculation gain L."""

    def __init__(self, K: Controller, L: np.ndarray | None = None) -> None:
        self.Ad, self.Bd, self.Cd, self.Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), T, method="zoh")
        self.x = np.zeros(self.Ad.shape[0])
        self.L = L

    def step(self, y: np.ndarray) -> np.ndarray:
        u = self.Cd @ self.x + self.Dd @ y
        s_applied = _achieved(u)
        self.x = self.Ad @ self.x + self.Bd @ y
        if self.L is not None:  # applied floor forces: u_j = s_j - s_{j+1}
            self.x += self.L @ (s_applied - np.r_[s_applied[1:], 0.0] - u)
        return s_applied


def _motion(n: int, amp: float = 0.01) -> np.ndarray:
    """Smooth floor motion (m, m/s) at 1.5 Hz: 5 displacements, velocities of floors 1, 3, 5."""
    t = np.arange(n) * T
    w = 2 * np.pi * 1.5
    return np.array([amp * np.sin(w * t + 0.1 * i) for i in range(5)]
                    + [amp * w * np.cos(w * t + 0.2 * i) for i in range(3)]).T


def _run(core: ControlCore, Y: np.ndarray, glitch: dict[int, np.ndarray] | None = None) -> tuple[np.ndarray, list]:
    names = core.plant.model.sensor_names
    out, results = [], []
    for k, y in enumerate(Y):
        r = core.on_sample(names, (glitch or {}).get(k, y), k * T, k * T)
        out.append(np.asarray(r.actuators.achieved))
        results.append(r)
    return np.array(out), results


def test_derived_limits_follow_the_documented_rule(lab: tuple[PlantContext, Controller]) -> None:
    """Each limit is 2 g times the peak |G(jw)| of the uncontrolled plant (python-control, refined by scipy)."""
    ctx, _ = lab
    sp = ctx.sp
    lim = derive_limits(ctx.model, ctx.p, 2 * G_STD)
    sys = control.ss(sp.A, sp.hinf.Bw[:, :1], sp.Cy, np.zeros((8, 1)))
    w_n = np.abs(np.linalg.eigvals(sp.A))
    for i in range(8):
        def gain(w: float, i: int = i) -> float:
            return -float(np.abs(control.frequency_response(sys[i, 0], [w]).magnitude).ravel()[0])
        peak = max(-sopt.minimize_scalar(gain, bounds=(0.95 * w, 1.05 * w), method="bounded").fun for w in w_n)
        assert lim.value[i] == pytest.approx(2 * G_STD * peak, rel=2e-3)
    # the rate limit of a displacement is the velocity limit of its floor (floors 1, 3, 5 are measured)
    np.testing.assert_allclose(lim.rate[[0, 2, 4]], lim.value[5:], rtol=1e-12)
    assert lim.value[4] > 1.0  # generous: metres for a lab building at 2 g, so real motion is never refused
    over = derive_limits(ctx.model, ctx.p, 2 * G_STD, position_limit=0.5, velocity_rate_limit=30.0)
    assert np.all(over.value[:5] == 0.5) and np.all(over.rate[5:] == 30.0)
    np.testing.assert_array_equal(over.value[5:], lim.value[5:])


def test_one_1e6_sample_leaves_the_next_commands_normal(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    Y = _motion(300)
    k0 = 150
    out, res = _run(_core(ctx, K), Y, {k0: np.full(8, 1e6)})
    assert not res[k0].ok and res[k0].reason.startswith("implausible_value")
    np.testing.assert_array_equal(out[k0], np.zeros(5))
    ref_clean = Reference(K)
    clean = np.array([ref_clean.step(y) for y in Y])
    ref_skip = Reference(K)  # the controller run on the samples without the glitch
    skip = np.array([ref_skip.step(y) for y in np.delete(Y, k0, axis=0)])
    scale = np.abs(clean).max()
    assert scale < 0.5 * 1732  # the clean run does not saturate
    np.testing.assert_allclose(out[k0 + 1:], skip[k0:], rtol=1e-9, atol=1e-9 * scale)
    # and close to the clean run: the only difference is one state update skipped, which the controller's slow modes
    # (sampled spectral radius ~0.998) carry for a while -- a few per cent of the peak, never a pinned actuator
    assert np.abs(out[k0 + 1:] - clean[k0 + 1:]).max() < 0.05 * scale


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow note with the checks off
@pytest.mark.parametrize("model_name", ["lab-5story-si", "lu-skelton-5story"])
def test_1e308_sample_never_gives_huge_or_non_finite_effort(model_name: str) -> None:
    ctx = PlantContext(load_model(model_name), np.zeros(10))
    K = solve_step_a(ctx.sp, 50.0 if model_name.startswith("lab") else 10.0).controller
    Y = _motion(60, 0.001)
    glitch = {20: np.full(8, 1e308), 21: np.full(8, -1e308), 40: np.r_[np.full(4, 1e308), np.zeros(4)]}
    for plausible in (True, False):
        core = _core(ctx, K, plausible=plausible)
        out, res = _run(core, Y, glitch)
        assert np.all(np.isfinite(out))
        for k in glitch:
            assert not res[k].ok and not np.any(out[k])
        normal = np.abs(np.delete(out, list(glitch), axis=0)).max()
        assert normal < 100.0 * np.abs(out[:20]).max()
        kind = "implausible_value" if plausible else "overflow"
        assert core.counts[kind] == 3, core.counts
        assert np.all(np.isfinite(core.controller.xc))


def test_rate_of_change_spike_is_refused_and_state_untouched(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    core = _core(ctx, K)
    lim = core.plausibility.limits
    Y = _motion(40)
    spike = Y[20].copy()
    spike[0] += 0.5 * lim.value[0]  # within the value limit, but a jump no floor makes in 2 ms
    assert abs(spike[0]) < lim.value[0] and 0.5 * lim.value[0] > lim.rate[0] * T
    out, res = _run(core, Y, {20: spike})
    assert res[20].reason.startswith("implausible_rate") and "floor_1.position" in res[20].reason
    ref = Reference(K)
    want = np.array([ref.step(y) for y in np.delete(Y, 20, axis=0)])
    np.testing.assert_allclose(np.delete(out, 20, axis=0), want, rtol=1e-9, atol=1e-9)


def test_fault_episode_resets_the_state(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    core = _core(ctx, K)
    Y = _motion(40)
    out, res = _run(core, Y, {k: np.full(8, 1e6) for k in range(20, 25)})  # 5 = fault_reset_samples
    assert core.counts["state_reset"] == 1 and any("reset" in e for e in res[25].events)
    ref = Reference(K)  # restarted from zero state at sample 25
    np.testing.assert_allclose(out[25:], [ref.step(y) for y in Y[25:]], rtol=1e-9, atol=1e-9)
    core = _core(ctx, K)  # 4 faults in a row: the state is kept
    out, _ = _run(core, Y, {k: np.full(8, 1e6) for k in range(20, 24)})
    ref = Reference(K)
    want = np.array([ref.step(y) for y in np.delete(Y, range(20, 24), axis=0)])
    np.testing.assert_allclose(np.delete(out, range(20, 24), axis=0), want, rtol=1e-9, atol=1e-9)
    assert core.counts["state_reset"] == 0


def test_saturation_fed_back_through_the_conditioning_gain(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    ref_lin = Reference(K)
    Ad, Cd = ref_lin.Ad, ref_lin.Cd
    R = 0.1 * np.linalg.norm(Cd, 2) ** 2 * np.eye(5)
    P = sla.solve_discrete_are(Ad.T, Cd.T, np.eye(Ad.shape[0]), R)
    L = Ad @ P @ Cd.T @ np.linalg.inv(Cd @ P @ Cd.T + R)
    assert np.max(np.abs(np.linalg.eigvals(Ad - L @ Cd))) < np.max(np.abs(np.linalg.eigvals(Ad)))
    # plausible motion that saturates the tendons (a strong design: small gamma)
    Ks = solve_step_a(ctx.sp, 3.0).controller
    Y = _motion(200, 0.05)
    core = _core(ctx, Ks)
    out, _ = _run(core, Y)
    assert core.counts["saturated"] > 20 and core.counts["overflow"] == 0
    ref_aw, ref_plain = Reference(Ks), Reference(Ks)
    Ads, Cds = ref_aw.Ad, ref_aw.Cd
    Rs = 0.1 * np.linalg.norm(Cds, 2) ** 2 * np.eye(5)
    Ps = sla.solve_discrete_are(Ads.T, Cds.T, np.eye(Ads.shape[0]), Rs)
    ref_aw.L = Ads @ Ps @ Cds.T @ np.linalg.inv(Cds @ Ps @ Cds.T + Rs)
    want = np.array([ref_aw.step(y) for y in Y])
    np.testing.assert_allclose(out, want, rtol=1e-7, atol=1e-6)
    plain = np.array([ref_plain.step(y) for y in Y])
    assert np.abs(plain - want).max() > 1.0  # the feedback changed the commands once saturated
    off, _ = _run(_core(ctx, Ks, anti_windup=False), Y)
    np.testing.assert_allclose(off, plain, rtol=1e-7, atol=1e-6)


def test_future_stamp_is_a_fault_and_not_the_reference(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    core = _core(ctx, K)
    names = ctx.model.sensor_names
    Y = _motion(80)
    out = []
    for k, y in enumerate(Y):
        stamp = 2e9 if k == 30 else k * T
        r = core.on_sample(names, y, stamp, k * T)
        out.append(np.asarray(r.actuators.achieved))
        if k == 30:
            assert not r.ok and r.reason.startswith("stamp_future")
    assert core.counts["stamp_future"] == 1 and core.counts["stamp_backwards"] == 0 and core.counts["valid"] == 79
    ref = Reference(K)
    want = np.array([ref.step(y) for y in np.delete(Y, 30, axis=0)])
    np.testing.assert_allclose(np.delete(np.array(out), 30, axis=0), want, rtol=1e-9, atol=1e-9)
    # a real pause (stamps and the receiving clock both advance 0.5 s, within stale_timeout 1 s) is no fault
    r = core.on_sample(names, Y[-1], 80 * T + 0.5, 80 * T + 0.5)
    assert r.ok and core.counts["stamp_future"] == 1
    # 11 periods ahead with no time passing is a fault; 9 is not (future_stamp_periods 10)
    t_last = 80 * T + 0.5
    assert not core.on_sample(names, Y[-1], t_last + 11 * T, t_last).ok
    assert core.on_sample(names, Y[-1], t_last + 9 * T, t_last).ok


def test_latency_accounting_percentiles_and_decimation(tmp_path: Path) -> None:
    from active_controller.accounting import Accounting
    from hybrid_common.atomic_files import write_json_atomically
    from hybrid_common.contract import monitor_every

    rng = np.random.default_rng(3)
    lat = rng.lognormal(np.log(300e-6), 0.5, 20000)
    acct = Accounting()
    for v in lat:
        acct.record(float(v))
    p = acct.percentiles_us()
    assert abs(p["p50"] - np.percentile(lat * 1e6, 50)) < 1.5 and abs(p["p99"] - np.percentile(lat * 1e6, 99)) < 1.5
    assert p["max"] == pytest.approx(lat.max() * 1e6)
    assert acct.recent_us()["max"] == pytest.approx(lat[-5000:].max() * 1e6)
    assert monitor_every(0.0, 500.0) == 1 and monitor_every(50.0, 500.0) == 10 and monitor_every(1e4, 500.0) == 1
    assert monitor_every(50.0, 1.0 / (1.0 / 500.0)) == 10  # the sim passes 1 / dt
    write_json_atomically(tmp_path / "s.json", {"a": 1})
    assert (tmp_path / "s.json").read_text().startswith("{") and list(tmp_path.iterdir()) == [tmp_path / "s.json"]


def test_late_burst_with_lost_samples_is_not_future(lab: tuple[PlantContext, Controller]) -> None:
    """The sender stalls 60 ms and sends 20-50 in a burst; the reader keeps the last ones: sample 45 (stamp 25
    periods after 20) arrives 1.7 ms after 20.  It leads the receiving clock by less than any sample before."""
    ctx, K = lab
    core = _core(ctx, K)
    names = ctx.model.sensor_names
    Y = _motion(60)
    for k in range(20):
        assert core.on_sample(names, Y[k], k * T, k * T).ok
    assert core.on_sample(names, Y[20], 20 * T, 20 * T + 0.060).ok
    assert core.on_sample(names, Y[45], 45 * T, 20 * T + 0.0617).ok
    assert core.counts["stamp_future"] == 0
