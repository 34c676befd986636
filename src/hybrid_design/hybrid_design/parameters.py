"""The start-up parameter table of the ``hybrid_design`` node (one row per parameter it declares itself).

The parameters that describe the loaded design (``p.<device>``, ``Ac``..``Dc``, ``*_shape``, ``energy_*``,
``hinf_true``, ``design_id``, ``inputs``, ``outputs``, ``margins`` as JSON) depend on the design and are declared
by the node from the design itself (:meth:`hybrid_design.node.HybridDesignNode._declare_design_parameters`), not
from this table.

Nothing here is settable at runtime: the node rejects every change (restart it with another design).  The rows in
:data:`DESCRIBING_ROWS` are start-up inputs that the node then sets to the loaded design's values (``gamma1``,
``mode``, ``model`` from the design file, ``design_file`` as the resolved path).
"""

from __future__ import annotations

from hybrid_common.params import AUTOSTART, RUN_ID_PARAM, Param

from hybrid_common import contract

# the engine options' rows carry their names
from .engine_options import GAIN_THRESHOLD, MEMORY_LIMIT, ORDER_BUDGET, ORDER_TOL, REDUCED_ORDER
from .order import DEFAULT_ORDER_BUDGET_S, DEFAULT_ORDER_TOL

#: Modes the node can compute a design in at start-up.
NODE_MODES = ("active", "passive", "hybrid")

DESIGN_NODE_PARAMETERS: tuple[Param, ...] = (
    Param("design_file", "", "Design file written by 'hybrid-design --out' ('' = compute one from model, gamma1 "
          "and mode). After start: the resolved path of the design in force."),
    Param("model", "", "Model to compute a design for: a built-in name or a YAML/JSON path (ignored with "
          "design_file). After start: the design's model name."),
    Param("gamma1", 10.0, "H-infinity limit on the drift/acceleration response to ground motion, > 0 (ignored "
          "with design_file). After start: the design's gamma1.", low=1e-9, high=1e12),
    Param("mode", "hybrid", "Design to compute (ignored with design_file). After start: the design's mode.",
          choices=NODE_MODES),
    Param(MEMORY_LIMIT, 0.0, "Largest memory one SDP of the computation may need (as 'hybrid-design "
          "--memory-limit' given in bytes, e.g. 8589934592 = 8 GiB); a larger problem is refused at start with its "
          "estimate (exit 2; docs/method.md section 12). Ignored with design_file.", "B", low=1.0,
          zero_means="the default: 50 % of the memory available at start"),
    Param(REDUCED_ORDER, "", "Model order of the synthesis, as 'hybrid-design --reduced-order': 'full'; an integer "
          "R in [1, floors] = the lowest R modes (close pairs kept together), every design verified and its bound "
          "certified on the full model; 'auto' = modes added until the certified bound changes by less than "
          "order_tol; '' = 'auto' when the full-order Step A is estimated over order_budget, else 'full' (0 is an "
          "error; a passive design takes only '' or 'full'; docs/method.md section 11). Ignored with design_file.",
          int_as_text=True),
    Param(ORDER_TOL, DEFAULT_ORDER_TOL, "Automatic order: relative change of the certified bound between orders "
          "that stops adding modes, and the modal/certified gap above which the design notes a truncation loss (as "
          "'hybrid-design --order-tol'). Ignored with design_file.", low=1e-9, high=0.999),
    Param(ORDER_BUDGET, DEFAULT_ORDER_BUDGET_S, "Estimated time of one SDP solve above which an order does not fit: "
          "the full order is then not the default and the automatic order adds no mode past it (as 'hybrid-design "
          "--order-budget'). Ignored with design_file.", "s", low=1e-6, high=1e6),
    Param(GAIN_THRESHOLD, 0.01, "Hybrid: relative gain over the active design at the start p below which the "
          "design notes that hybrid gains nothing and the iteration stops as soon as it can tell (as "
          "'hybrid-design --gain-threshold'; 0 = never stop early). Ignored with design_file.",
          low=0.0, high=0.999),
    Param("out", "", "Directory (or *.yaml path) for a computed design and its .params.yaml ('' = a new "
          "temporary directory)."),
    Param("params_file", "", "Also write a ROS 2 --params-file YAML of the design there ('' = do not)."),
    Param("sample_rate", 0.0, "Rate the design's margins are computed at (as 'hybrid-design --sample-rate'); a "
          "design file that states its margins keeps them.", "Hz", low=1e-3, high=1e5,
          zero_means="the model file's sample_rate, the rate the testbed runs it at"),
    Param("push_to_sim", contract.NODE_SIM, "Node whose set_parameters_atomically service receives p.<device>; "
          "a relative name resolves in this node's namespace, an absolute one is used as is; '' = no push."),
    Param("push_to_controller", contract.NODE_CONTROLLER, "Node whose set_parameters_atomically service receives "
          "K (Ac..Dc, *_shape), p.<device> and design_id; relative to this node's namespace unless absolute; "
          "'' = no push."),
    Param("push_timeout", 10.0, "Longest wait for each target's service to appear and for its answer.", "s",
          low=0.001, high=3600.0),
    AUTOSTART,
    RUN_ID_PARAM,
)

#: Start-up inputs the node overwrites with the loaded design's values (declared writable for the node itself;
#: the on-set callback still rejects every change from outside).
DESCRIBING_ROWS = ("design_file", "model", "gamma1", "mode")
