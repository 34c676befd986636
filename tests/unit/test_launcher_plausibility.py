"""The launcher hands the run's ground-motion PGA to the controller as ``plausibility_pga`` (issue 18, item 3): its
plausibility limits are a small multiple of the response at the PGA of the run, not of a fixed 1 g."""

from __future__ import annotations

from pathlib import Path

from hybrid_testbed.run import TestbedRun
from hybrid_testbed.testbed_config import TestbedConfig as Config


def _params(tmp_path: Path, design_pga: float) -> dict:
    cfg = Config(name="t", model="lab-5story-si", cpu_affinity=False, realtime_priority=0)
    run = TestbedRun(cfg, tmp_path / "design.yaml", None, 100, {}, tmp_path, log=lambda _s: None,  # type: ignore[arg-type]
                     design_pga=design_pga)
    return run._controller_params()


def test_the_run_pga_becomes_the_controllers_plausibility_pga(tmp_path: Path) -> None:
    assert _params(tmp_path, 0.3 * 9.80665)["plausibility_pga"] == 0.3 * 9.80665
    assert "plausibility_pga" not in _params(tmp_path, 0.0)  # unknown: the controller's own default
