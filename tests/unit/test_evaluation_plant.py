"""The evaluation plant against independent computations: a fine-step ODE solution of the continuous delayed system
(actuator lag, fractional transport delay, table filter), scipy's cont2discrete for a whole-sample delay, the
ideal simulator for an empty evaluation model, hand-computed command limits and the sensor statistics."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from hybrid_common.evaluation_model import evaluation_model_from_dict, load_evaluation_model
from hybrid_common.model import load_model, model_from_dict
from structure_sim.evaluation_plant import EvaluationPlant
from structure_sim.simulation import StructureSimulator

MASSES = (3.0, 2.0, 1.5)
STIFF = (900.0, 700.0, 500.0)
DAMP = (2.0, 1.5, 1.0)


def three_story() -> object:
    """A small 3-story SI model with a brace on every story (independent of the shipped models)."""
    return model_from_dict({
        "name": "three", "units": "SI",
        "floors": [{"mass": m, "story_stiffness": k, "story_damping": d} for m, k, d in zip(MASSES, STIFF, DAMP)],
        "sensors": {"signals": ["floor_1.position", "floor_3.position", "floor_2.velocity"]},
        "control": {"floors": [1, 2, 3]},
        "performance": [{"kind": "drift", "story": 1}],
        "actuators": [{"story": i, "type": "brace", "angle_deg": 20.0} for i in (1, 2, 3)],
    })


def reference_matrices() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``M, D, K`` and the story-to-floor incidence written out by hand for the 3-story model."""
    M = np.diag(MASSES)

    def chain(v: tuple[float, ...]) -> np.ndarray:
        k1, k2, k3 = v
        return np.array([[k1 + k2, -k2, 0.0], [-k2, k2 + k3, -k3], [0.0, -k3, k3]])

    T = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]])
    return M, chain(DAMP), chain(STIFF), T


@pytest.mark.parametrize("actuators, table, delay", [
    ({"tau": 0.03}, {"omega_n": 40.0, "zeta": 0.6}, 0.037),            # 1.85 samples
    ({"omega_n": 60.0, "zeta": 0.5}, {"tau": 0.01}, 0.013),           # 0.65 samples
])
def test_actuator_dynamics_fractional_delay_and_table_match_a_fine_ode_solution(actuators, table, delay):
    h = 0.02
    ev = evaluation_model_from_dict({"name": "t", "actuators": actuators, "delay": delay, "table": table})
    plant = EvaluationPlant(three_story(), ev, h)
    d_whole = int(np.floor(delay / h))
    assert (plant.delayed.d, plant.delayed.frac) == (d_whole, pytest.approx(delay / h - d_whole))
    rng = np.random.default_rng(3)
    n_steps = 40
    cmd = rng.normal(0.0, 5.0, (n_steps, 3))
    ag = rng.normal(0.0, 1.0, n_steps + 1)
    M, D, K, T = reference_matrices()
    Minv = np.linalg.inv(M)
    second = "omega_n" in actuators

    def command_at(t: float) -> np.ndarray:
        j = int(np.floor((t - delay) / h + 1e-9))
        return cmd[j] if 0 <= j < n_steps else np.zeros(3)

    def rhs(t: float, z: np.ndarray, c: np.ndarray) -> np.ndarray:
        q, qd = z[:3], z[3:6]
        k = min(int(t / h), n_steps - 1)
        a_g = ag[k] + (ag[k + 1] - ag[k]) * (t - k * h) / h
        if second:  # s'' + 2 zeta w s' + w^2 s = w^2 c
            w, zt = actuators["omega_n"], actuators["zeta"]
            s, sd = z[6:9], z[9:12]
            act = np.concatenate([sd, w**2 * (c - s) - 2 * zt * w * sd])
            rest = z[12:]
        else:
            s = z[6:9]
            act = (c - s) / actuators["tau"]
            rest = z[9:]
        if "omega_n" in table:
            wt, zt = table["omega_n"], table["zeta"]
            at = rest[0]
            tab = np.array([rest[1], wt**2 * (a_g - at) - 2 * zt * wt * rest[1]])
        else:
            at = rest[0]
            tab = np.array([(a_g - at) / table["tau"]])
        qdd = Minv @ (T @ s - D @ qd - K @ q) - at
        return np.concatenate([qd, qdd, act, tab])

    # integrate piecewise between the sample instants and the instants where a delayed command arrives
    arrivals = {j * h + delay for j in range(n_steps) if j * h + delay < n_steps * h}
    breaks = sorted({k * h for k in range(n_steps + 1)} | arrivals)
    nz = plant.n_continuous
    z = np.zeros(nz)
    ref = [z.copy()]
    for a, b in zip(breaks[:-1], breaks[1:]):
        c = command_at(0.5 * (a + b))
        z = scipy.integrate.solve_ivp(rhs, (a, b), z, args=(c,), rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
        if np.isclose(b / h, round(b / h)):
            ref.append(z.copy())
    ref = np.array(ref)
    got = [plant.x[:nz].copy()]
    for k in range(n_steps):
        plant.step_story(cmd[k], ag[k], ag[k + 1])
        got.append(plant.x[:nz].copy())
    got = np.array(got)
    scale = np.abs(ref).max(axis=0) + 1e-12
    assert np.max(np.abs(got - ref) / scale) < 1e-7


def test_whole_sample_delay_matches_cont2discrete_with_a_shift_register():
    h, d = 0.01, 2
    ev = evaluation_model_from_dict({"name": "t", "delay": d * h})
    plant = EvaluationPlant(three_story(), ev, h)
    assert (plant.delayed.d, plant.delayed.frac) == (d, 0.0)
    M, D, K, T = reference_matrices()
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ K, -Minv @ D]])
    B = np.hstack([np.vstack([np.zeros((3, 3)), Minv @ T]), np.concatenate([np.zeros(3), -np.ones(3)])[:, None]])
    Phi, Gam, *_ = scipy.signal.cont2discrete((A, B, np.eye(6), np.zeros((6, 4))), h, method="zoh")
    rng = np.random.default_rng(5)
    cmd = rng.normal(0.0, 3.0, (30, 3))
    ag = rng.normal(0.0, 1.0, 30)
    x = np.zeros(6)
    for k in range(30):
        c_arrived = cmd[k - d] if k >= d else np.zeros(3)
        x = Phi @ x + Gam @ np.concatenate([c_arrived, [ag[k]]])
        plant.step_story(cmd[k], ag[k])      # ground held (ZOH) when no next value is given
        np.testing.assert_allclose(plant.x[:6], x, rtol=1e-9, atol=1e-12)


def test_empty_evaluation_model_is_the_ideal_simulator():
    model = load_model("lab-5story-si")
    p = model.p_upper * 0.3
    plant = EvaluationPlant(model, evaluation_model_from_dict({"name": "ideal"}), 0.002, p)
    ideal = StructureSimulator(model, 0.002, p, noise_std=0.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        f = rng.normal(0.0, 50.0, 5)
        ag, ag1 = rng.normal(0.0, 1.0, 2)
        r1, r2 = plant.response(f), ideal.response(f)
        np.testing.assert_allclose(r1.abs_acc, r2.abs_acc, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(plant.measure(), ideal.measure(noisy=False), rtol=1e-9, atol=1e-12)
        plant.step(f, ag, ag1)
        ideal.step(f, ag, ag1)
    np.testing.assert_allclose(plant.x[:10], ideal.x, rtol=1e-8, atol=1e-12)


def test_command_limits_at_the_sample_instant():
    h = 0.002
    ev = evaluation_model_from_dict({"name": "t", "actuators": {"dead_band": 2.0, "force_limit": 50.0,
                                                               "rate_limit": 10000.0, "stroke_limit": 0.01}})
    plant = EvaluationPlant(three_story(), ev, h)
    room = 10000.0 * h  # 20 N per sample
    # dead band 2 N then rate limit from the stored previous command (0)
    np.testing.assert_allclose(plant.process_command(np.array([1.5, -7.0, 100.0])), [0.0, -5.0, room])
    plant.x[plant.n_continuous:plant.n_continuous + 3] = [45.0, 0.0, 0.0]  # previous command
    # 100 N -> 98 (dead band) -> 50 (force limit) -> within 20 N of 45 -> 50
    np.testing.assert_allclose(plant.process_command(np.array([100.0, 0.0, 0.0]))[0], 50.0)
    # stroke: story 2 elongation drift cos(20 deg) beyond 1 cm stops a command pushing further out only
    plant.x[:] = 0.0
    plant.x[1] = 0.02 / np.cos(np.deg2rad(20.0))  # floor 2 moves 2 cm: story 2 drift +, story 3 drift -
    out = plant.process_command(np.array([0.0, 10.0, 10.0]))
    np.testing.assert_allclose(out, [0.0, 0.0, 8.0])  # story 2 pushes out -> 0; story 3 pulls back -> allowed


def test_sensor_noise_bias_dropout_statistics():
    ev = evaluation_model_from_dict({"name": "t", "sensors": {
        "position": {"noise": 1e-3, "bias": 5e-4, "dropout": 0.1},
        "velocity": {"noise_percent": 2.0, "range": 0.5, "dropout": 0.05, "dropout_value": "nan"}}})
    plant = EvaluationPlant(three_story(), ev, 0.01, seed=7)
    Y = np.array([plant.measure() for _ in range(20000)])
    pos, vel = Y[:, :2], Y[:, 2]
    assert abs(np.mean(pos[1:] == pos[:-1]) - 0.1) < 0.01  # a dropped sample repeats the previous value
    fresh = pos[1:][pos[1:] != pos[:-1]]
    assert abs(fresh.mean() - 5e-4) < 5e-5 and abs(fresh.std() / 1e-3 - 1.0) < 0.03
    assert abs(np.isnan(vel).mean() - 0.05) < 0.01
    v = vel[~np.isnan(vel)]
    assert abs(v.mean()) < 5e-4 and abs(v.std() / (0.02 * 0.5) - 1.0) < 0.03
    again = EvaluationPlant(three_story(), ev, 0.01, seed=7)
    np.testing.assert_array_equal(np.array([again.measure() for _ in range(100)]), Y[:100])


def test_quantisation_levels_and_saturation():
    bits, rng_ = 8, 0.01
    ev = evaluation_model_from_dict({"name": "t", "sensors": {"position": {"bits": bits, "range": rng_,
                                                                          "noise": 4e-3}}})
    plant = EvaluationPlant(three_story(), ev, 0.01, seed=2)
    Y = np.array([plant.measure() for _ in range(5000)])[:, :2]
    step = 2 * rng_ / 2**bits
    codes = Y / step
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)
    assert codes.min() == -(2 ** (bits - 1)) and codes.max() == 2 ** (bits - 1) - 1  # noise reaches full scale
    assert len(np.unique(codes)) > 100


def test_builtin_table_model_runs_on_the_lab_building():
    model = load_model("lab-5story-si")
    ev = load_evaluation_model("lab-5story-si-table")
    plant = EvaluationPlant(model, ev, 0.002, model.p_upper * 0.5)
    assert plant.describe()["delay_samples"] == [0, pytest.approx(0.6)]
    assert plant.building.story_stiffness[2] == pytest.approx(0.88 * 2.2e5)
    for k in range(500):
        y = plant.measure()
        plant.step(np.zeros(5), np.sin(2 * np.pi * 1.5 * k * 0.002))
    assert np.all(np.isfinite(y)) and 1e-4 < np.abs(plant.response().q).max() < 0.05
