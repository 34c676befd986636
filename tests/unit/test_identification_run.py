"""The identification run without ROS: the excitation ground motions, ``hybrid-testbed --excitation`` options and
the zero design (bare building, zero controller) it runs with."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hybrid_common.design_io import load_design
from hybrid_testbed.children import fake_daq_argv
from hybrid_testbed.cli import build_parser
from hybrid_testbed.testbed_config import ConfigError, apply_overrides, load_config
from hybrid_testbed.testbed_design import ensure_design
from structure_sim.ground_motion import EXCITATIONS, GroundMotionError, excitation, make_ground_motion


def _cfg(*argv: str):  # noqa: ANN202
    args = build_parser().parse_args(["lab-5story-si", *argv])
    return apply_overrides(load_config(args.config), args)


@pytest.mark.parametrize("kind", EXCITATIONS)
def test_excitation_rms_and_band(kind: str) -> None:
    dt, band, rms = 0.002, (1.0, 12.0), 0.3
    gm = excitation(kind, 40.0, dt, band, rms, seed=4)
    assert gm.t[-1] == pytest.approx(40.0) and gm.a.size == 20001
    assert np.sqrt(np.mean(gm.a**2)) == pytest.approx(rms, rel=1e-9)
    assert abs(gm.a[0]) < 1e-9 and abs(gm.a[-1]) < 1e-9  # tapered: starts and ends at rest
    f, psd = scipy.signal.welch(gm.a, fs=1 / dt, nperseg=4096)
    inside = psd[(f >= band[0]) & (f <= band[1])].sum() / psd.sum()
    assert inside > 0.9, inside


def test_excitation_errors_name_the_field() -> None:
    with pytest.raises(GroundMotionError, match="excitation_band"):
        excitation("chirp", 10.0, 0.01, (5.0, 60.0), 0.5)  # above Nyquist (50 Hz)
    with pytest.raises(GroundMotionError, match="excitation_band"):
        excitation("chirp", 10.0, 0.01, (5.0, 2.0), 0.5)
    with pytest.raises(GroundMotionError, match="excitation_rms"):
        excitation("white_noise", 10.0, 0.01, (1.0, 5.0), 0.0)
    gm, a = make_ground_motion("sine_sweep", dt=0.005, duration=6.0, excitation_band=(0.5, 10.0),
                               excitation_rms=0.2)
    assert a.size == 1201 and np.sqrt(np.mean(a**2)) == pytest.approx(0.2, rel=1e-3)


def test_excitation_options_make_an_identification_run(tmp_path) -> None:
    cfg = _cfg("--excitation", "chirp", "--band", "0.5", "15", "--rms", "0.4", "--duration", "30")
    assert cfg.design_mode == "identification" and cfg.ground_motion["kind"] == "chirp"
    kw = cfg.ground_kwargs()
    assert kw["excitation_band"] == (0.5, 15.0) and kw["excitation_rms"] == 0.4
    sim = cfg.sim_ground_params()
    assert (sim["ground_motion"], sim["excitation_band_low"], sim["excitation_band_high"], sim["excitation_rms"]) \
        == ("chirp", 0.5, 15.0, 0.4)
    with pytest.raises(ConfigError, match="ground_motion.band"):
        _cfg("--excitation", "white_noise", "--band", "5", "600")  # above half the sample rate
    with pytest.raises(ConfigError, match="--rms"):
        _cfg("--excitation", "white_noise", "--rms", "-1")
    bridge = _cfg("--excitation", "sine_sweep", "--band", "1", "12", "--rms", "0.3", "--plant", "bridge")
    argv = fake_daq_argv(bridge, load_design(ensure_design(bridge, tmp_path, use_cache=False, log=lambda _m: None)),
                         tmp_path / "model.yaml", 1, 2)
    i = argv.index("--excitation-band")
    assert argv[argv.index("--ground-motion") + 1] == "sine_sweep"
    assert [float(v) for v in argv[i + 1:i + 3]] == [1.0, 12.0]
    assert float(argv[argv.index("--excitation-rms") + 1]) == 0.3
    design = load_design(ensure_design(cfg, tmp_path, use_cache=False, log=lambda _m: None))
    assert design.data["mode"] == "identification"
    assert np.all(design.p == 0)
    assert design.controller.Ac.shape == (0, 0)
    assert design.controller.Dc.shape == (len(design.model.input_names), len(design.model.sensor_names))
    assert np.all(design.controller.Dc == 0)
