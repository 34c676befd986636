"""``docs/parameters.md`` generated from the nodes' parameter tables (one table per node, one source of truth).

``python -m hybrid_testbed.parameter_docs --write docs/parameters.md`` rewrites the document;
``tests/unit/test_parameter_docs.py`` fails when the document and the tables differ.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from active_controller.parameters import CONTROLLER_PARAMETERS
from hybrid_common.params import table_markdown
from hybrid_design.parameters import DESIGN_NODE_PARAMETERS
from structure_sim.parameters import BRIDGE_PARAMETERS, SIM_PARAMETERS

from hybrid_testbed.parameters import RECORDER_PARAMETERS

HEADER = """# Node parameters

Generated from the parameter tables in the code (`python -m hybrid_testbed.parameter_docs --write
docs/parameters.md`); do not edit by hand.  Every parameter is a ROS 2 parameter (`--ros-args -p name:=value`),
declared with a descriptor holding its description, unit and range (`ros2 param describe` shows them).  A value
outside its range is refused at start (exit 2, the message names the parameter and the range) or, for a
parameter settable at runtime, by the set-parameters service with the same message; the old value stays.
Numeric parameters accept an integer or a float.  The model-derived parameters (`p.<device>` for each passive
device of the model, in the model's units, checked against the device's box; the design node's `Ac`..`Dc`)
are declared from the model or the design file and are not listed here.
"""

SECTIONS = (
    ("structure_sim (`structure-sim`)", SIM_PARAMETERS),
    ("testbed_bridge (`testbed-bridge`)", BRIDGE_PARAMETERS),
    ("active_controller (`active-controller`)", CONTROLLER_PARAMETERS),
    ("hybrid_design (`hybrid-design-node`)", DESIGN_NODE_PARAMETERS),
    ("hybrid_record (`hybrid-record`)", RECORDER_PARAMETERS),
)


def render() -> str:
    """The whole document."""
    return HEADER + "".join("\n" + table_markdown(title, table) for title, table in SECTIONS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Render docs/parameters.md from the nodes' parameter tables.")
    ap.add_argument("--write", metavar="PATH", help="write the document here (default: print it)")
    args = ap.parse_args(argv)
    text = render()
    if args.write:
        Path(args.write).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
