"""The design node's engine options (``memory_limit``, ``reduced_order``, ``gain_threshold``): invalid values are
refused at start with exit 2 naming the parameter, and a reduced-order design computed by the node on a small
generated building meets ``gamma1`` on the full model (checked on a closed loop built by hand)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import rclpy
import scipy.linalg as sla
import yaml
from hybrid_common.design_io import load_design
from hybrid_common.model import load_model
from hybrid_design.buildings import si_building
from independent import peak_gain, shear_building_loop
from rclpy.context import Context
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.parameter import Parameter
from ros_harness import ros_env, run_node

# may run beside another test (pytest.ini, marker parallel): design computations and exit codes, no real-time check
pytestmark = pytest.mark.parallel

# reachable by a 2-mode controller on the generated 5-story building (tests/unit/test_design_reduction.py)
GAMMA1 = 33.0


@pytest.fixture(scope="module")
def si5_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("model") / "si5.yaml"
    path.write_text(yaml.safe_dump(si_building(5)))
    return path


@pytest.mark.timeout(120)
def test_invalid_options_exit_2_naming_the_parameter(si5_file: Path, tmp_path: Path, ros_domain: int) -> None:
    base = {"model": str(si5_file), "mode": "active", "gamma1": GAMMA1, "out": str(tmp_path / "out")}
    cases = [  # (parameter, values, text the message must contain)
        ("reduced_order", {"reduced_order": 6}, "[1, 5]"),  # more modes than floors
        ("reduced_order", {"reduced_order": -1}, "full order"),  # below the table's range
        ("reduced_order", {"reduced_order": 0}, "'auto', 'full' or a number of modes >= 1"),  # 0: as the CLI
        ("reduced_order", {"mode": "passive", "reduced_order": "auto"}, "passive"),  # never silently ignored
        ("gain_threshold", {"mode": "hybrid", "gain_threshold": 1.5}, "[0, 0.999]"),
        ("memory_limit", {"memory_limit": 1000.0}, "exceeds the memory limit"),  # refused before any SDP
    ]
    env = ros_env(tmp_path, ros_domain)
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda c: run_node("hybrid-design-node", env, {**base, **c[1]}, timeout=90), cases))
    for (field, _, text), r in zip(cases, results):
        assert r.returncode == 2, (field, r.returncode, r.stderr)
        assert field in r.stderr and text in r.stderr, (field, r.stderr)
        assert "Traceback" not in r.stderr and "--memory-limit" not in r.stderr, (field, r.stderr)
    assert not list((tmp_path / "out").glob("*.yaml"))  # nothing computed


@pytest.mark.timeout(120)
def test_reduced_order_design_computed_by_the_node(si5_file: Path, tmp_path: Path, ros_domain: int,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from hybrid_design.node import HybridDesignNode

    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    logged: list[tuple[str, str]] = []
    info = RcutilsLogger.info

    def record(self: RcutilsLogger, message: str, **kwargs: object) -> bool:
        logged.append((self.name, str(message)))
        return info(self, message, **kwargs)

    monkeypatch.setattr(RcutilsLogger, "info", record)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = None
    try:
        node = HybridDesignNode(context=ctx, parameter_overrides=[
            Parameter("model", value=str(si5_file)), Parameter("mode", value="active"),
            Parameter("gamma1", value=GAMMA1), Parameter("reduced_order", value=2),
            Parameter("memory_limit", value=float(2**30)), Parameter("out", value=str(tmp_path / "out")),
            Parameter("push_to_sim", value=""), Parameter("push_to_controller", value="")])
        assert node.get_parameter("reduced_order").value == 2
        d = load_design(node.design_path)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    # the engine's size estimate went through the node's logger, with the limit given
    assert any(name == "hybrid_design" and "on 2 modes" in msg and "limit 1.0 GiB" in msg for name, msg in logged), \
        logged
    model = load_model(si5_file)
    K = d.controller
    assert K.Ac.shape == (4, 4)  # designed on two modes: order 2 r
    # the full closed loop built by hand from M, D, K: stable, within gamma1, energy below the written bound
    Acl, B, C, D = shear_building_loop(model, d.p, K)
    assert np.linalg.eigvals(Acl).real.max() < 0
    assert peak_gain(Acl, B, C, D) <= GAMMA1 * (1 + 1e-6)
    n = model.n_floors
    Cy = np.zeros((len(model.sensors), 2 * n))
    for i, s in enumerate(model.sensors):
        Cy[i, s.floor - 1 + (n if s.quantity == "velocity" else 0)] = 1.0
    C2 = model.control_weight * np.hstack([K.Dc @ Cy, K.Cc])
    energy = float(np.trace(C2 @ sla.solve_continuous_lyapunov(Acl, -B @ B.T) @ C2.T))
    assert energy <= float(d.data["energy_bound"]) * (1 + 1e-6)


def test_cli_defaults_match_the_node_table() -> None:
    """The node's defaults are the CLI's (one meaning of each option)."""
    from hybrid_design.cli import build_parser
    from hybrid_design.parameters import DESIGN_NODE_PARAMETERS

    args = build_parser().parse_args([])
    rows = {p.name: p.default for p in DESIGN_NODE_PARAMETERS}
    assert rows["gain_threshold"] == args.gain_threshold
    assert args.memory_limit is None and rows["memory_limit"] == 0.0  # both: the engine's default
    assert args.reduced_order is None and rows["reduced_order"] == ""  # both: the default rule
    assert args.order_tol == rows["order_tol"] and args.order_budget == rows["order_budget"]


def test_every_engine_option_has_a_flag_and_a_node_parameter() -> None:
    """Each front end can name every option an engine error may name: a CLI flag the parser takes, and the
    node's parameter of the option's own name."""
    from hybrid_design.cli import OPTION_FLAGS, build_parser
    from hybrid_design.engine_options import ENGINE_OPTIONS
    from hybrid_design.parameters import DESIGN_NODE_PARAMETERS

    assert set(OPTION_FLAGS) == set(ENGINE_OPTIONS)
    flags = {a.dest: a.option_strings for a in build_parser()._actions}
    for option, flag in OPTION_FLAGS.items():
        assert flag in flags[option], (option, flag)
    assert set(ENGINE_OPTIONS) <= {p.name for p in DESIGN_NODE_PARAMETERS}
