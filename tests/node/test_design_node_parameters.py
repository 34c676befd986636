"""The design node declares exactly its table (plus the parameters that describe the design), with the table's
descriptors, and refuses every change; an in-process node in the test's claimed ROS domain (``ros_domain``), no
push targets."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import rclpy
from hybrid_common.design_io import load_design
from rclpy.context import Context
from rclpy.parameter import Parameter

# may run beside another test (pytest.ini, marker parallel): declared parameters, no real-time check
pytestmark = pytest.mark.parallel

BIN = Path(sys.executable).parent
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}  # every rclpy node declares these


@pytest.fixture(scope="module")
def design_file(paper_active_design_file: Path) -> Path:
    """The paper's active design (tests/conftest.py: computed once per session)."""
    return paper_active_design_file


@pytest.mark.timeout(60)
def test_declared_parameters_are_the_table(design_file: Path, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch, ros_domain: int) -> None:
    from hybrid_design.node import HybridDesignNode
    from hybrid_design.parameters import DESCRIBING_ROWS, DESIGN_NODE_PARAMETERS

    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    d = load_design(design_file)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = None
    try:
        node = HybridDesignNode(context=ctx, parameter_overrides=[
            Parameter("design_file", value=str(design_file)), Parameter("push_to_sim", value=""),
            Parameter("push_to_controller", value=""), Parameter("push_timeout", value=2)])
        names = set(node.list_parameters([], 0).names) - RCLPY_OWN
        table = {p.name for p in DESIGN_NODE_PARAMETERS}
        # the design's own parameters, written out from the design file here
        design_own = {f"p.{n}" for n in d.model.device_names}
        design_own |= {m for m in ("Ac", "Bc", "Cc", "Dc")} | {f"{m}_shape" for m in ("Ac", "Bc", "Cc", "Dc")}
        design_own |= {"energy_bound", "energy_true", "hinf_true", "design_id", "inputs", "outputs", "margins"}
        assert names == table | design_own, (names - table - design_own, (table | design_own) - names)

        for row in DESIGN_NODE_PARAMETERS:
            desc = node.describe_parameter(row.name)
            assert row.description in desc.description, row.name
            assert desc.read_only == (row.name not in DESCRIBING_ROWS), row.name
            if row.low is not None and row.high is not None and not row.zero_means:  # else no descriptor range
                (rng,) = desc.floating_point_range
                assert (rng.from_value, rng.to_value) == (row.low, row.high), row.name
        values = {p.name: p.value for p in node.get_parameters(sorted(table))}
        # start-up values, and the describing rows set to the design's values
        assert values["push_timeout"] == 2 and values["push_to_sim"] == "" and values["out"] == ""
        assert values["gamma1"] == 10.0 and values["mode"] == "active" and values["model"] == d.model.name
        assert Path(values["design_file"]) == design_file.resolve()

        # nothing can be changed: the describing rows through the node's callback (naming them), the others
        # are read only
        for name, value in (("gamma1", 5.0), ("mode", "hybrid"), ("push_timeout", 3.0), ("design_id", "x")):
            (res,) = node.set_parameters([Parameter(name, value=value)])
            assert not res.successful, name
            assert "read only" in res.reason or "read-only" in res.reason, (name, res.reason)
        (res,) = node.set_parameters([Parameter("gamma1", value=5.0)])
        assert "gamma1" in res.reason
        assert node.get_parameter("gamma1").value == 10.0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
