"""Evaluation (hybrid_testbed.evaluation / hybrid-evaluate) against offline, independent computations.

Independent references: the continuous building assembled here by hand from the model's floors (not via
``plant.structural_matrices``) and simulated with ``scipy.signal.lsim`` on the same piecewise-linear record
(the AT2 samples on the time-scaled axis, linearly interpolated); the sampled closed loop re-built with
``scipy.signal.lsim`` over every sample interval (force held, ground linear) and ``cont2discrete`` for the
controller.  Tolerances are stated at each assertion.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.signal as ssig
from hybrid_common.model import load_model
from hybrid_design.engine import design_active
from hybrid_testbed.eval_config import DesignSpec, EvalConfig, zero_controller
from hybrid_testbed.eval_criteria import CRITERIA, story_heights
from hybrid_testbed.eval_jobs import make_jobs, run_jobs
from hybrid_testbed.eval_perturbation import perturbed_model
from hybrid_testbed.eval_simulation import ground_acceleration, simulate_closed_loop
from hybrid_testbed.evaluation import evaluate
from independent import peak_gain, shear_building_loop
from structure_sim.ground_motion import load_record

from hybrid_testbed import evaluate_cli

LU = "lu-skelton-5story"
RATE = 20.0  # Hz, normalised model (shortest modal period 4.6 s -> > 90 samples per period)
DUR = 60.0  # s of the time-scaled record (6 s of El Centro at time scale 10)
P_PASSIVE = np.array([0.5, 0.5, 0.25, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.12726])


@pytest.fixture(scope="module")
def lu():
    return load_model(LU)


@pytest.fixture(scope="module")
def active(lu):
    return design_active(lu, 10.0)


def continuous_building(model, p=None):
    """Hand-assembled ``M qdd + D qd + K q = f - M 1 a_g``: state ``[q; qd]``, inputs ``[a_g]``; outputs
    ``[q; qd; qdd + a_g]``."""
    N = model.n_floors
    k = np.array(model.story_stiffness, float)
    d = np.array(model.story_damping, float)
    m = np.array(model.masses, float)
    if p is not None:
        for dev, v in zip(model.devices, p):
            if dev.kind == "stiffness":
                k[dev.location - 1] += v
            elif dev.kind == "damping":
                d[dev.location - 1] += v
            else:
                m[dev.location - 1] += v

    def assemble(c):
        Kx = np.zeros((N, N))
        for i in range(N):  # story i+1 between floor i+1 and floor i
            Kx[i, i] += c[i]
            if i > 0:
                Kx[i - 1, i - 1] += c[i]
                Kx[i, i - 1] -= c[i]
                Kx[i - 1, i] -= c[i]
        return Kx

    Kx, Dx, Minv = assemble(k), assemble(d), np.diag(1.0 / m)
    A = np.block([[np.zeros((N, N)), np.eye(N)], [-Minv @ Kx, -Minv @ Dx]])
    Bg = np.concatenate([np.zeros(N), -np.ones(N)])[:, None]
    Bf = np.vstack([np.zeros((N, N)), Minv])
    C = np.vstack([np.hstack([np.eye(N), np.zeros((N, N))]), np.hstack([np.zeros((N, N)), np.eye(N)]),
                   np.hstack([-Minv @ Kx, -Minv @ Dx])])
    return A, Bg, Bf, C


def record_on_grid(t, time_scale=10.0, scale=1.0):
    gm = load_record("el_centro")
    return scale * np.interp(t, gm.t * time_scale, gm.a, left=0.0, right=0.0)


def lsim_peaks(model, p, t):
    A, Bg, _, C = continuous_building(model, p)
    N = model.n_floors
    _, Y, _ = ssig.lsim((A, Bg, C, np.zeros((3 * N, 1))), record_on_grid(t), t)
    q, acc = Y[:, :N], Y[:, 2 * N:]
    drift = np.diff(np.hstack([np.zeros((len(t), 1)), q]), axis=1)
    return q, drift, acc


def test_ground_motion_is_the_interpolated_record() -> None:
    dt = 1.0 / RATE
    ag = ground_acceleration("el_centro", 1.5, dt, 10.0, DUR)
    t = np.arange(ag.size) * dt
    assert ag.size == int(DUR * RATE) + 1
    np.testing.assert_allclose(ag, record_on_grid(t, 10.0, 1.5), rtol=0, atol=1e-12)


@pytest.mark.timeout(60)
def test_uncontrolled_peaks_match_lsim_on_fine_grid(lu) -> None:
    """Sampled exact simulation vs lsim on a 10x finer grid: identical at the samples (1e-7 relative), peaks
    within 0.2 % (the evaluation only sees the samples; inter-sample maxima of modes with > 90 samples per
    period differ by < 0.1 %)."""
    dt = 1.0 / RATE
    ag = ground_acceleration("el_centro", 1.0, dt, 10.0, DUR)
    r = simulate_closed_loop(lu, np.zeros(10), zero_controller(lu), ag, dt)
    assert r.path == "linear"
    fine = np.arange(int(DUR * RATE * 10) + 1) * dt / 10
    q, drift, acc = lsim_peaks(lu, None, fine)
    scale = np.abs(q).max()
    np.testing.assert_allclose(r.q, q[::10], rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(r.abs_acc, acc[::10], rtol=0, atol=1e-7 * np.abs(acc).max())
    d_eval = np.diff(np.hstack([np.zeros((r.q.shape[0], 1)), r.q]), axis=1)
    assert np.abs(d_eval).max() == pytest.approx(np.abs(drift).max(), rel=2e-3)
    assert np.abs(r.abs_acc).max() == pytest.approx(np.abs(acc).max(), rel=2e-3)


@pytest.fixture(scope="module")
def small_eval(lu, active):
    designs = [DesignSpec("passive", P_PASSIVE, zero_controller(lu)), DesignSpec("active", active.p, active.controller)]
    cfg = EvalConfig(records=("el_centro", "northridge"), scales=(0.5, 1.0), sample_rate=RATE, duration=DUR,
                     perturbations=2)
    return evaluate(lu, designs, cfg, scheduler="serial")


def test_uncontrolled_criteria_are_one(small_eval) -> None:
    row = small_eval.table[0]
    assert row["design"] == "uncontrolled"
    for j in ("J1", "J2", "J3", "J4", "J5", "J6", "J8"):
        assert row[j] == 1.0, j
    assert row["J7"] == 0.0 and row["J9"] == 0.0
    for c in small_eval.cases:
        if c["design"] == "uncontrolled":
            assert all(c[j] == 1.0 for j in ("J1", "J2", "J3", "J4", "J5", "J6", "J8"))


def test_passive_criteria_match_scipy(lu, small_eval) -> None:
    """J1 (peak drift ratio), J2, J4 of the passive design from lsim at the sample times (h = 1 for the
    normalised model), worst over records x scales; linear system, so the scales give the same ratio."""
    t = np.arange(int(DUR * RATE) + 1) / RATE
    assert np.all(story_heights(lu) == 1.0)
    _, d0, a0 = lsim_peaks(lu, None, t)
    _, d1, a1 = lsim_peaks(lu, P_PASSIVE, t)
    j1 = np.abs(d1).max() / np.abs(d0).max()
    j2 = np.abs(a1).max() / np.abs(a0).max()
    rms = lambda x: np.sqrt(np.mean(x**2, axis=0))  # noqa: E731
    j4 = rms(d1).max() / rms(d0).max()
    cases = [c for c in small_eval.cases if c["design"] == "passive" and c["perturbation"] == 0
             and c["record"] == "el_centro"]
    assert len(cases) == 2
    for c in cases:
        assert c["J1"] == pytest.approx(j1, rel=1e-6)
        assert c["J2"] == pytest.approx(j2, rel=1e-6)
        assert c["J4"] == pytest.approx(j4, rel=1e-6)
        assert c["J7"] == 0.0


def test_active_sampled_loop_matches_interval_lsim(lu, active) -> None:
    """The sampled closed loop re-built independently: controller by ``cont2discrete`` (ZOH), plant by lsim over
    each interval with the floor force held and the ground acceleration linear; 1e-8 relative."""
    dt = 1.0 / RATE
    n = 200
    ag = ground_acceleration("el_centro", 1.0, dt, 10.0, (n - 1) * dt)
    r = simulate_closed_loop(lu, active.p, active.controller, ag, dt)
    K = active.controller
    Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), dt, method="zoh")
    A, Bg, Bf, _ = continuous_building(lu, active.p)
    N = lu.n_floors
    B = np.hstack([Bf, Bg])
    sys_c = ssig.StateSpace(A, B, np.eye(2 * N), np.zeros((2 * N, N + 1)))
    sens = [(s.floor - 1) + (N if s.quantity == "velocity" else 0) for s in lu.sensors]
    x, xc = np.zeros(2 * N), np.zeros(K.Ac.shape[0])
    Q = np.empty((n, N))
    for k in range(n):
        Q[k] = x[:N]
        y = x[sens]
        u = Cd @ xc + Dd @ y  # braces at angle 0 without limits: floor forces = u on floors 1..5
        xc = Ad @ xc + Bd @ y
        if k + 1 < n:
            U = np.array([np.r_[u, ag[k]], np.r_[u, ag[k + 1]]])
            _, _, xs = ssig.lsim(sys_c, U, [0.0, dt], X0=x)
            x = xs[-1]
    np.testing.assert_allclose(r.q, Q, rtol=0, atol=1e-8 * np.abs(Q).max())


def test_stepwise_pipeline_equals_linear_path_and_saturation(active) -> None:
    si = load_model("lab-5story-si")
    a = design_active(si, 146.0)
    dt = 1.0 / 500.0
    ag = ground_acceleration("el_centro", 1.0, dt, 1.0, 5.0)
    lin = simulate_closed_loop(si, a.p, a.controller, ag, dt)
    step = simulate_closed_loop(si, a.p, a.controller, ag, dt, force_stepwise=True)
    assert lin.path == "linear" and step.path == "stepwise" and step.saturated == 0.0
    np.testing.assert_allclose(lin.q, step.q, rtol=0, atol=1e-10 * np.abs(lin.q).max())
    np.testing.assert_allclose(lin.s, step.s, rtol=0, atol=1e-9 * np.abs(lin.s).max())
    # a strong motion drives the tendons (2 kN, pretension 1 kN, 30 deg) into saturation: stepwise path
    big = simulate_closed_loop(si, a.p, a.controller, ag * 100.0, dt)
    assert big.path == "stepwise" and big.saturated > 0
    from hybrid_common.actuation import ActuatorMap

    assert np.abs(big.s).max() <= ActuatorMap(si).max_story_force.max() * (1 + 1e-12)
    free = simulate_closed_loop(si, a.p, a.controller, ag * 100.0, dt, saturation=False)
    assert np.abs(free.s).max() > np.abs(big.s).max()


def test_robustness_hinf_is_true_norm_of_perturbed_loop(lu, active, small_eval) -> None:
    rows = {r["design"]: r for r in small_eval.robust_table}
    assert set(rows) == {"passive", "active"}
    hs = []
    for i in (1, 2):
        pm = perturbed_model(lu, i, 0.10, 0)
        f_k = np.array(pm.story_stiffness) / np.array(lu.story_stiffness)
        f_d = np.array(pm.story_damping) / np.array(lu.story_damping)
        assert np.all(np.abs(f_k - 1) <= 0.10) and np.all(np.abs(f_d - 1) <= 0.10) and np.any(f_k != 1)
        hs.append(peak_gain(*shear_building_loop(pm, active.p, active.controller)))  # hand-built loop + sweep
    assert rows["active"]["hinf_worst"] == pytest.approx(max(hs), rel=1e-3)
    assert rows["active"]["hinf_nominal"] == pytest.approx(active.verification.hinf_true, rel=1e-6)
    assert perturbed_model(lu, 1, 0.1, 0) == perturbed_model(lu, 1, 0.1, 0)  # seeded
    assert perturbed_model(lu, 1, 0.1, 0) != perturbed_model(lu, 1, 0.1, 1)


@pytest.mark.timeout(180)
@pytest.mark.parametrize(("parent_threads", "worker_threads"), [(2, 1), (1, 2)])
def test_serial_and_dask_local_cluster_are_bit_identical(lu, active, parent_threads, worker_threads,
                                                         monkeypatch) -> None:
    """The same numbers serially, on worker processes and on a scheduler by address, when this process runs
    its BLAS with ``parent_threads`` and the workers start with ``OPENBLAS_NUM_THREADS=worker_threads``: the
    cases set their own count.  Without it the last bits differ (the report: force_peak 2.8566963715402194
    serially, 2.85669637154022 on the cluster)."""
    from dask.distributed import LocalCluster
    from threadpoolctl import threadpool_limits

    designs = [DesignSpec("active", active.p, active.controller)]
    cfg = EvalConfig(records=("el_centro", "loma_prieta"), scales=(1.0,), sample_rate=RATE, duration=30.0,
                     perturbations=1).validate()
    jobs = make_jobs(lu, designs, cfg)
    assert len(jobs) == 2 + 2 * 2
    # a nanny's pre-spawn-environ gives way to the variables already set (and writes its own into os.environ)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        monkeypatch.setenv(var, str(worker_threads))
    with threadpool_limits(limits=parent_threads):
        serial = run_jobs(jobs, "serial")
        dask_rows = run_jobs(jobs, "local", n_workers=2)
        # an existing scheduler, by address (what --scheduler ADDRESS does), with a worker of two threads
        with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as cluster:
            remote = run_jobs(jobs, cluster.scheduler_address)
    for a, b in zip(serial, dask_rows):
        a, b = dict(a), dict(b)
        a.pop("wall_s"), b.pop("wall_s")
        assert a == b  # exact float equality, every key
    assert len(remote) == len(serial)
    for a, b in zip(serial, remote):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {k: v for k, v in b.items() if k != "wall_s"}


def test_cli_design_file_serial(tmp_path, lu, active) -> None:
    from hybrid_common.design_io import save_design
    from hybrid_design.report import summary_dict

    path = tmp_path / "d.yaml"
    save_design(path, summary_dict(active), lu)
    out = tmp_path / "out"
    rc = evaluate_cli.main(["--design", str(path), "--records", "el_centro", "--scales", "1", "--duration", "20",
                            "--sample-rate", "10", "--scheduler", "serial", "--out", str(out), "--quiet",
                            "--no-active", "--mcap"])
    assert rc == 0
    for f in ("table.csv", "cases.csv", "evaluation.json", "time_histories.png", "peak_profiles.png", "table.png",
              "hybrid_el_centro.mcap"):
        assert (out / f).is_file(), f
    data = json.loads((out / "evaluation.json").read_text())
    names = [r["design"] for r in data["table"]]
    assert names == ["uncontrolled", "hybrid", "passive"]
    assert all(isinstance(data["table"][1][j], float) for j in CRITERIA)
    from hybrid_testbed.mcap_reader import read_messages

    res = read_messages(out / "hybrid_el_centro.mcap", ["/structure/response"])
    assert res.complete and len(res.messages) == 201


@pytest.mark.parametrize("argv, field", [
    (["--gamma1", "10", "--scales", "-1"], "scales"),
    (["--gamma1", "10", "--scales", "nan"], "scales"),
    (["--gamma1", "10", "--records", "kobe"], "records"),
    (["--gamma1", "10", "--perturbations", "-2"], "perturbations"),
    (["--gamma1", "10", "--sample-rate", "0"], "sample_rate"),
    (["--gamma1", "10", "--perturbation-size", "1.5"], "perturbation_size"),
    (["--gamma1", "-1"], "--gamma1"),
    (["--gamma1", "10", "--scheduler", "nowhere"], "--scheduler"),
    (["--design", "/nonexistent/d.yaml"], "--design"),
])
def test_cli_bad_input_names_the_field(argv, field, capsys) -> None:
    rc = evaluate_cli.main([*argv, "--quiet", "--scheduler", "serial"] if "--scheduler" not in argv else
                           [*argv, "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and field in err, err


def test_cli_requires_a_design_source(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        evaluate_cli.main(["--quiet"])
    assert exc.value.code == 2
    assert "--design" in capsys.readouterr().err


def test_unstable_sampled_loop_is_reported_not_simulated(lu) -> None:
    """Positive velocity feedback (negative damping) makes the loop unstable: reported, not simulated."""
    from hybrid_common.plant import Controller

    Dc = np.zeros((5, 8))
    for j, f in enumerate((1, 3, 5)):
        Dc[f - 1, 5 + j] = 1.0
    K = Controller(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((5, 0)), Dc)
    dt = 1.0 / RATE
    ag = ground_acceleration("el_centro", 1.0, dt, 10.0, 50.0)
    r = simulate_closed_loop(lu, np.zeros(10), K, ag, dt)
    assert not r.stable and r.spectral_radius >= 1.0 and math.isfinite(r.spectral_radius)
    assert r.q.shape[0] == 0
    ev = evaluate(lu, [DesignSpec("bad", np.zeros(10), K)], EvalConfig(records=("el_centro",), scales=(1.0,),
                                                                       sample_rate=RATE, duration=50.0),
                  scheduler="serial")
    assert ev.table[1]["J1"] == math.inf and ev.table[1]["hinf"] == math.inf
