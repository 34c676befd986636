"""The parameter table of the ``active_controller`` node (one row per parameter; ``docs/parameters.md``).

Declared with :func:`hybrid_common.params.declare_table`; the dynamic rows are validated with
:func:`hybrid_common.params.check` in the node's on-set callback.  Not in the table (their names and defaults come
from the design file, i.e. from the model): ``p.<device>`` (the passive parameters the controller is validated
against, model units) and the controller matrices ``Ac``, ``Bc``, ``Cc``, ``Dc`` (row-major doubles) with
``Ac_shape`` .. ``Dc_shape`` (``[rows, cols]``); all of them are settable at runtime (validated together).
"""

from __future__ import annotations

from hybrid_common.constants import DEFAULT_SAMPLE_RATE_HZ
from hybrid_common.params import Param

CONTROLLER_PARAMETERS: tuple[Param, ...] = (
    Param("design_file", "", "Design file (YAML or JSON written by hybrid-design) holding the model, p and the "
          "controller K; required.", unit="path"),
    Param("model", "", "Built-in model name or model file overriding the design's embedded model (its sensor and "
          "input names must equal the design's); '' = the design's model."),
    Param("design_id", "", "Id of the design in force (reported in the status); '' at start = the design file's "
          "id.", dynamic=True),
    Param("sample_rate", DEFAULT_SAMPLE_RATE_HZ, "Rate the controller is discretised at; must equal the plant's "
          "sensor rate.", unit="Hz", low=0.01, high=100000.0, dynamic=True),
    Param("discretisation", "zoh", "Discretisation of the continuous design: zero-order hold or Tustin.",
          choices=("zoh", "tustin"), dynamic=True),
    Param("require_stable_controller", True, "Refuse controllers whose own Ac is unstable (they diverge whenever "
          "the loop opens).", dynamic=True),
    Param("stale_timeout", 0.0, "Sensors are stale (safe_hold, zero force, state reset on resumption) when no "
          "valid sample arrived for this long.", unit="s", low=0.001, high=10.0,
          dynamic=True, zero_means="5 sample periods"),
)
