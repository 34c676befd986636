"""Declarative node parameters: one table per node (name, type, default, unit, range, description).

A table is a tuple of :class:`Param`.  :func:`declare_table` declares every row on an rclpy node with a
``ParameterDescriptor`` (description with the unit, read-only unless the row is ``dynamic``, the numeric range
as ``floating_point_range``/``integer_range``, choices in ``additional_constraints``), validates the start-up
values and returns them by name; :func:`check` validates one value (the nodes' on-set callbacks use it for the
dynamic rows); :func:`table_markdown` renders a table for ``docs/parameters.md``.

The validation is ROS-free; only :func:`declare_table` touches rclpy (imported there).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from .arming import DISARM_RAMP_DEFAULT_S, DISARM_RAMP_RANGE_S
from .errors import StartupError


@dataclass(frozen=True)
class Param:
    """One parameter of a node.

    ``default`` fixes the type (``bool``, ``int``, ``float``, ``str``, or a list of those).  A numeric row accepts
    an integer or a float on the command line (``sample_rate:=500`` or ``500.0``).  ``low``/``high`` bound a
    numeric value (inclusive, ``None`` = unbounded); ``zero_means`` documents a zero that stands for a default
    (``0`` is then accepted below ``low``); ``choices`` restricts a string; ``int_as_text``: a string row that
    also takes an integer (``reduced_order:=4`` as well as ``reduced_order:=auto``), kept as its decimal text.
    ``safety``: a dynamic row that is a safety setting -- the node refuses to change it while it is armed (force
    passing; disarm first).
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    dynamic: bool = False
    zero_means: str = ""
    int_as_text: bool = False
    safety: bool = False

    @property
    def runtime_text(self) -> str:
        """When the row can be set: ``yes``, ``no`` or ``not while armed`` (``safety``)."""
        return "not while armed" if self.dynamic and self.safety else "yes" if self.dynamic else "no"

    @property
    def kind(self) -> str:
        """``bool``, ``int``, ``float``, ``str`` or ``list``."""
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "float"
        if isinstance(d, (list, tuple)):
            return "list"
        return "str"

    def range_text(self) -> str:
        """The allowed range in words (used in every error message and in the document)."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind in ("int", "float"):
            fmt = (lambda x: str(int(x))) if self.kind == "int" else (lambda x: f"{x:g}")
            lo = "-inf" if self.low is None else fmt(self.low)
            hi = "inf" if self.high is None else fmt(self.high)
            text = f"[{lo}, {hi}]"
            if self.zero_means:
                text += f" or 0 ({self.zero_means})"
            return text
        return ""


def check(spec: Param, value: Any) -> tuple[Any, str | None]:
    """Convert ``value`` to the row's type and validate it: ``(value, None)`` or ``(value, reason)``.

    The reason names the parameter and the allowed range.
    """
    kind = spec.kind
    where = f"{spec.name}"
    if kind in ("int", "float"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{where}: expected a number in {spec.range_text()}{_unit(spec)}, got {value!r}"
        v = float(value)
        if kind == "int":
            if not math.isfinite(v) or v != int(v):
                return value, f"{where}: expected an integer in {spec.range_text()}, got {value!r}"
            v = int(v)
        elif not math.isfinite(v):
            return value, f"{where}: must be a finite number in {spec.range_text()}{_unit(spec)}, got {value!r}"
        if spec.zero_means and v == 0:
            return v, None
        if (spec.low is not None and v < spec.low) or (spec.high is not None and v > spec.high):
            return v, f"{where}: must be in {spec.range_text()}{_unit(spec)}, got {value!r}"
        return v, None
    if kind == "bool":
        if not isinstance(value, bool):
            return value, f"{where}: expected true or false, got {value!r}"
        return value, None
    if kind == "str":
        if spec.int_as_text and isinstance(value, int) and not isinstance(value, bool):
            value = str(value)
        if not isinstance(value, str):
            return value, f"{where}: expected a string, got {value!r}"
        if spec.choices and value not in spec.choices:
            return value, f"{where}: must be {spec.range_text()}, got {value!r}"
        return value, None
    return list(value), None


def _unit(spec: Param) -> str:
    return f" {spec.unit}" if spec.unit else ""


def find(table: Sequence[Param], name: str) -> Param | None:
    """The row called ``name``, or ``None``."""
    return next((p for p in table if p.name == name), None)


def declare_table(node: Any, table: Iterable[Param], overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Declare every row of ``table`` on ``node`` and return the validated start-up values by name.

    ``overrides`` replaces a row's default (e.g. a model-derived default).  An invalid start-up value raises
    :class:`StartupError` naming the parameter and the allowed range.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values: dict[str, Any] = {}
    for spec in table:
        default = (overrides or {}).get(spec.name, spec.default)
        kind = spec.kind
        desc = ParameterDescriptor(description=_description(spec), read_only=not spec.dynamic)
        if kind in ("int", "float"):
            desc.dynamic_typing = True  # 500 and 500.0 are both accepted
            if spec.low is not None and spec.high is not None and not spec.zero_means:
                if kind == "int":
                    desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
                else:
                    desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                                    to_value=float(spec.high), step=0.0)]
        if spec.choices:
            desc.additional_constraints = spec.range_text()
        if kind == "list" or spec.int_as_text:
            desc.dynamic_typing = True
        try:
            raw = node.declare_parameter(spec.name, default, desc).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise StartupError(f"{spec.name}: must be {spec.range_text() or 'a ' + kind}"
                               f"{_unit(spec)} ({exc})") from None
        if kind == "list" and raw is None:
            raw = []
        value, reason = check(spec, raw)
        if reason:
            raise StartupError(reason)
        values[spec.name] = value
    return values


def _description(spec: Param) -> str:
    parts = [spec.description]
    if spec.unit:
        parts.append(f"Unit: {spec.unit}.")
    rng = spec.range_text()
    if rng:
        parts.append(f"Range: {rng}.")
    parts.append("Settable at runtime, but not while armed (a safety setting)." if spec.dynamic and spec.safety
                 else "Settable at runtime." if spec.dynamic else "Read only after start.")
    return " ".join(parts)


def table_markdown(title: str, table: Sequence[Param], intro: str = "") -> str:
    """A Markdown section for one node's table (``docs/parameters.md``)."""
    lines = [f"## {title}", ""]
    if intro:
        lines += [intro, ""]
    lines += ["| name | type | default | unit | range | runtime | description |",
              "|---|---|---|---|---|---|---|"]
    for p in table:
        default = p.default if p.kind != "str" else (repr(p.default) if p.default else "''")
        if p.kind == "bool":
            default = str(p.default).lower()
        rng = p.range_text().replace("|", "\\|")
        lines.append(f"| `{p.name}` | {p.kind} | `{default}` | {p.unit} | {rng} | "
                     f"{p.runtime_text} | {p.description.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


#: Rows shared by the hot-path nodes (sim, bridge, controller): one definition each.
SERIALIZED_IO = Param("serialized_io", True, "Hot path on serialized CDR (hybrid_common.cdr): the hot-path topic "
                      "received raw and the other direction published pre-serialized; false: rclpy message objects "
                      "(same wire format either way).")
EXECUTOR = Param("executor", "events", "Executor: rclpy's EventsExecutor (less CPU per message) or the "
                 "SingleThreadedExecutor; both are driven by the signal-safe spin loop.",
                 choices=("events", "single_threaded"))
#: The rows every managed (lifecycle) node shares (:mod:`hybrid_common.arming`, docs/running_a_test.md).
AUTOSTART = Param("autostart", True, "Lifecycle: configure and activate (arm) at start, as a node that is not "
                  "managed; false: start unconfigured and wait for the transitions on ~/change_state (the launcher, "
                  "the control host or `ros2 lifecycle set`).")
DISARM_RAMP = Param("disarm_ramp_s", DISARM_RAMP_DEFAULT_S, "Lifecycle deactivate (disarm): the force is ramped "
                    "linearly to zero over this long (the j-th sample after the disarm passes 1 - j / "
                    "round(disarm_ramp_s * sample_rate) of it), then zero.", unit="s", low=DISARM_RAMP_RANGE_S[0],
                    high=DISARM_RAMP_RANGE_S[1])


#: The ``run_id`` parameter every node of a testbed run declares (``hybrid_common.contract.RUN_ID_KEY``).
RUN_ID_PARAM = Param("run_id", "", "Id of the testbed run this node belongs to (hybrid-testbed sets one per run; "
                     "letters, digits, '-', '_', '.', at most 64): in the status, summary and record files, in "
                     "the commands' header.frame_id; a plant with a run id ignores (and counts) commands of another "
                     "run.  '' = no run id.")


def run_id_value(values: dict[str, Any]) -> str:
    """The validated ``run_id`` of a node's declared values (:data:`RUN_ID_PARAM`), or raise :class:`StartupError`
    naming the field and the allowed characters."""
    from .contract import check_run_id

    try:
        return check_run_id(str(values.get(RUN_ID_PARAM.name, "")))
    except ValueError as exc:
        raise StartupError(str(exc)) from exc
