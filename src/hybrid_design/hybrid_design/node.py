"""ROS 2 node ``hybrid_design``: serves one design and pushes it to the sim and controller nodes.

Thin translation layer: the design comes from a design file (:func:`hybrid_common.design_io.load_design`) or is
computed once at start-up by the engine (:mod:`hybrid_design.engine`); flattening for ROS parameters is
:func:`hybrid_design.report.ros_params`, the same translation as the ``--params-file`` the CLI writes.

Parameters (read at start-up; the table is :data:`hybrid_design.parameters.DESIGN_NODE_PARAMETERS`):

* ``design_file``: a design written by ``hybrid-design --out``; or ``model`` (built-in name or file), ``gamma1``
  (> 0) and ``mode`` (``active`` | ``passive`` | ``hybrid``) to compute one (progress is logged).  With
  ``design_file`` the other three are ignored (a warning when they disagree with the file).
* ``memory_limit`` (bytes, 0 = 50 % of the memory available), ``reduced_order`` (``'auto'``, ``'full'``, a number
  of modes, ``''`` = the default rule; :mod:`hybrid_design.order`), ``order_tol``, ``order_budget``,
  ``gain_threshold`` (hybrid, default 0.01): the engine options of ``hybrid-design --memory-limit``,
  ``--reduced-order``, ``--order-tol``, ``--order-budget``, ``--gain-threshold`` for a computed design; the
  engine's messages (SDP size estimates, rejected steps) go to this node's log.
* ``out``: directory (or ``*.yaml`` path) for a computed design and its ``.params.yaml`` (default: a new temp dir).
* ``params_file``: also write a ROS 2 ``--params-file`` YAML there, so the other nodes can start without this one.
* ``push_to_sim`` (default ``structure_sim``), ``push_to_controller`` (default ``active_controller``): nodes
  whose parameter services receive ``p.<device>`` and ``Ac``..``Dc_shape`` + ``design_id`` + ``design_fingerprint``
  (``set_parameters_atomically``); a relative name resolves in this node's namespace (in ``/lab1``:
  ``/lab1/structure_sim``), an absolute one is used as is; ``''`` disables a push.  ``push_timeout`` (s, default
  10) bounds the wait for each service and for its answer; a node that is not running is a warning, not an error.

Declared on this node after start-up, describing the design (changes are rejected): ``p.<device>``, ``Ac``,
``Bc``, ``Cc``, ``Dc`` (row-major doubles), ``Ac_shape``.. (``[rows, cols]``), ``gamma1``, ``energy_bound``,
``energy_true``, ``hinf_true`` (NaN when the file lacks them), ``design_id``, ``mode``, ``model``, ``inputs``,
``outputs``, ``margins`` (JSON: the ``margins`` block of the design summary, :mod:`hybrid_design.margins`, at
``sample_rate``; computed when the design file does not state them, written into a computed design's file like
``hybrid-design`` does, and logged as one line), plus the start-up parameters above.

Interfaces (topic names relative, from :mod:`hybrid_common.contract`): ``~/push`` (``std_srvs/Trigger``)
schedules a new push (e.g. after the sim restarted; the answer is immediate, the outcome is logged and
published); ``hybrid_design/design_id`` (``contract.DESIGN_ID``, ``std_msgs/String``, latched); after every push
``hybrid_design/push_status`` (``contract.PUSH_STATUS``, ``std_msgs/String``, latched) with the JSON
``{"design_id": ..., "complete": bool, "targets": {"p": T, "K": T}}``, ``T = {"node": absolute node name,
"state": "accepted" | "rejected" | "unavailable" | "skipped", "reason": str}`` (:func:`push_status`).

Service calls never block a callback: pushes run from ``main`` with ``call_async`` and
``spin_once``/``spin_until_future_complete`` on the node's one executor, between its spins
(:func:`hybrid_common.ros_runtime.run_node`'s ``between_spins``).

Exit codes (``hybrid_common.errors.CONSOLE_SCRIPTS``): 0 normal end, SIGINT or SIGTERM (a clean shutdown, as every
node); 2 invalid parameter (the message names it and the allowed range); 3 ``gamma1`` cannot be met; 4 solver or
verification failure (3 and 4 only for a design computed at start-up).
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybrid_common.controller_params import CONTROLLER_PARAMS, MATRICES, design_fingerprint
from hybrid_common.design_io import Design, controller_to_dict, load_design, save_design
from hybrid_common.errors import ExitCode, StartupError
from hybrid_common.lifecycle import ManagedNode
from hybrid_common.model import ModelError, load_model
from hybrid_common.params import AUTOSTART, declare_table, run_id_value
from hybrid_common.ros_runtime import (
    node_argument_parser,
    parse_node_command_line,
    refuse_undeclared_parameters,
    run_node,
)
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterValue, SetParametersResult
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from hybrid_common import contract

from .engine_options import EngineOptionError
from .margins import design_margins, margins_line
from .order import check_passive_order
from .parameters import DESCRIBING_ROWS, DESIGN_NODE_PARAMETERS, NODE_MODES  # noqa: F401 - NODE_MODES re-exported
from .report import ros_params, summary_dict, write_ros_params
from .results import DesignError, InfeasibleGammaError, SynthesisError

#: Push status states (``contract.PUSH_STATUS``).
ACCEPTED, REJECTED, UNAVAILABLE, SKIPPED = "accepted", "rejected", "unavailable", "skipped"
#: ``what`` of a push target -> its key in the push status (``p`` to the sim, ``K`` to the controller).
STATUS_KEY = {"sim": "p", "controller": "K"}


class ControlRequiredError(DesignError):
    """Passive mode: no passive design in the box meets ``gamma1`` (exit code 3)."""


class _DeclaringView:
    """What :func:`declare_table` sees of the node: the rows of ``DESCRIBING_ROWS`` are declared without ROS's
    read-only flag so that the node can set them to the loaded design's values afterwards; changes from outside
    are still rejected (by the node's on-set callback, with a reason naming the parameter)."""

    def __init__(self, node: Node) -> None:
        self._node = node

    def declare_parameter(self, name: str, value: Any, descriptor: ParameterDescriptor) -> Any:
        if name in DESCRIBING_ROWS:
            descriptor.read_only = False
        return self._node.declare_parameter(name, value, descriptor)


def _value_msg(value: Any, typ: Parameter.Type) -> ParameterValue:
    """``rcl_interfaces/ParameterValue`` with an explicit type (empty arrays keep their type)."""
    msg = ParameterValue(type=typ.value)
    field = {Parameter.Type.DOUBLE: "double_value", Parameter.Type.INTEGER: "integer_value",
             Parameter.Type.STRING: "string_value", Parameter.Type.DOUBLE_ARRAY: "double_array_value",
             Parameter.Type.INTEGER_ARRAY: "integer_array_value",
             Parameter.Type.STRING_ARRAY: "string_array_value"}[typ]
    setattr(msg, field, value)
    return msg


def _typed(name: str, value: Any) -> tuple[Any, Parameter.Type]:
    """The ROS type of one design parameter (``p.*`` and scalars double, shapes integer arrays...)."""
    if name.endswith("_shape"):
        return [int(v) for v in value], Parameter.Type.INTEGER_ARRAY
    if name in MATRICES:
        return [float(v) for v in value], Parameter.Type.DOUBLE_ARRAY
    if name in ("inputs", "outputs"):
        return [str(v) for v in value], Parameter.Type.STRING_ARRAY
    if isinstance(value, str):
        return value, Parameter.Type.STRING
    return float(value), Parameter.Type.DOUBLE


def _number(value: Any, default: float = math.nan) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


@dataclass
class PushTarget:
    """One node whose ``set_parameters_atomically`` service receives part of the design."""

    what: str  # 'sim' or 'controller'
    node_name: str  # absolute
    client: Any
    params: dict[str, tuple[Any, Parameter.Type]]
    outcome: str = ""
    ok: bool = False
    state: str = ""  # ACCEPTED, REJECTED or UNAVAILABLE after a push
    reason: str = ""

    def request(self) -> SetParametersAtomically.Request:
        req = SetParametersAtomically.Request()
        req.parameters = [ParameterMsg(name=k, value=_value_msg(v, t)) for k, (v, t) in self.params.items()]
        return req


class HybridDesignNode(ManagedNode):
    """The design node (see module docstring).  A lifecycle node: configure loads or computes the design (blocking)
    and schedules the push; with ``autostart`` (default) that happens in the constructor."""

    start_rows = (AUTOSTART,)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("hybrid_design", **kwargs)
        refuse_undeclared_parameters(self)
        self.push_requested = False
        self.start_lifecycle()

    def configure_node(self) -> None:
        """Lifecycle configure: load or compute the design, declare its parameters, publish its id, schedule the
        push."""
        self.design, self.design_path = self._obtain_design()
        d = self.design
        self.summary = self._summary(d)
        if not isinstance(self.summary.get("margins"), dict):  # a design file without them: as the CLI would
            self.summary["margins"] = design_margins(d.model, d.p, d.controller, d.gamma1, self._margin_rate(d.model))
        self.get_logger().info(margins_line(self.summary["margins"]))
        self.ros = ros_params(self.summary, self.design_path)
        params_file = str(self.start["params_file"])
        if params_file:
            try:
                Path(params_file).parent.mkdir(parents=True, exist_ok=True)
                write_ros_params(params_file, self.summary, self.design_path)
            except OSError as exc:
                raise StartupError(f"params_file {params_file!r}: cannot write: {exc}") from None
            self.get_logger().info(f"ROS 2 parameters file written: {params_file}")
        self._declare_design_parameters()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.push_timeout = float(self.start["push_timeout"])
        sim_params = {k: _typed(k, v) for k, v in self.ros["structure_sim"]["ros__parameters"].items()
                      if k.startswith("p.")}
        ctrl_src = self.ros["active_controller"]["ros__parameters"]
        ctrl_keys = (*CONTROLLER_PARAMS, *(k for k in ctrl_src if k.startswith("p.")))
        ctrl_params = {k: _typed(k, ctrl_src[k]) for k in ctrl_keys}
        ctrl_params["design_id"] = (d.design_id, Parameter.Type.STRING)
        ctrl_params["design_fingerprint"] = (design_fingerprint(d.model.name, d.model.p_to_dict(d.p), d.controller),
                                             Parameter.Type.STRING)
        self.targets: list[PushTarget] = []
        self.skipped: dict[str, str] = {}  # status key -> why (the push parameter is '')
        for what, pname, params in (("sim", "push_to_sim", sim_params),
                                    ("controller", "push_to_controller", ctrl_params)):
            target = str(self.start[pname]).strip()
            if not target:
                self.skipped[STATUS_KEY[what]] = f"{pname} is ''"
                continue
            srv = self._target_service(pname, target)
            client = self.create_client(SetParametersAtomically, srv)
            node_name = srv[: -len("/set_parameters_atomically")]
            self.targets.append(PushTarget(what, node_name, client, params))

        self.pub_id = self.create_publisher(String, contract.DESIGN_ID, contract.latched_qos())
        self.pub_id.publish(String(data=d.design_id))
        self.pub_status = self.create_publisher(String, contract.PUSH_STATUS, contract.latched_qos())
        self.push_requested = True  # the start-up push
        self.last_push = "not pushed yet"
        self.create_service(Trigger, "~/push", self._on_push)
        s = self.summary
        self.get_logger().info(
            f"design {d.design_id} ({s.get('mode', '?')}, model {d.model.name}, gamma1 {d.gamma1:g}) from "
            f"{self.design_path}: p {d.model.p_to_dict(d.p)}, {d.controller.Ac.shape[0]} controller states, "
            f"energy {_number(s.get('energy_true')):.6g}, ||T1||inf {_number(s.get('hinf_true')):.6g}")

    # --- obtaining the design ---------------------------------------------------------------------

    def _declare_start_parameters(self) -> dict[str, Any]:
        """Declare :data:`DESIGN_NODE_PARAMETERS` (validated: fails before any long computation)."""
        values = declare_table(_DeclaringView(self), [r for r in DESIGN_NODE_PARAMETERS if r.name != AUTOSTART.name])
        for pname in ("push_to_sim", "push_to_controller"):
            if str(values[pname]).strip():
                self._target_service(pname, str(values[pname]).strip())
        self.run_id = run_id_value(values)
        return values

    def _target_service(self, pname: str, target: str) -> str:
        """The absolute ``set_parameters_atomically`` service of a push target (relative: in this node's
        namespace, remaps apply; absolute: as is)."""
        try:
            return self.resolve_service_name(target.rstrip("/") + "/set_parameters_atomically")
        except (NameValidationException, ValueError, RuntimeError) as exc:
            raise StartupError(f"{pname}: {target!r} is not a valid node name (e.g. '{contract.NODE_SIM}' or "
                               f"'/lab1/{contract.NODE_SIM}'; '' disables the push): {exc}") from None

    def _obtain_design(self) -> tuple[Design, Path]:
        self.start = self._declare_start_parameters()
        design_file, model_name = str(self.start["design_file"]), str(self.start["model"])
        gamma1, mode, out = float(self.start["gamma1"]), str(self.start["mode"]), str(self.start["out"])
        if design_file:
            try:
                design = load_design(design_file)
            except OSError as exc:
                raise StartupError(f"design_file {design_file!r}: cannot read: {exc}") from None
            except (KeyError, TypeError, ModelError) as exc:
                raise StartupError(f"design_file {design_file!r}: not a valid design file: {exc}") from None
            if model_name and model_name != design.model.name:
                self.get_logger().warning(f"model {model_name!r} ignored: design_file holds model "
                                          f"{design.model.name!r}")
            return design, Path(design_file).resolve()
        if not model_name:
            raise StartupError("design_file or model: give a design file (from 'hybrid-design --out') or a model "
                               "(built-in name or file) with gamma1 and mode to compute one")
        model = load_model(model_name)
        path = Path(out) if out else Path(tempfile.mkdtemp(prefix="hybrid_design_"))
        if path.suffix not in (".yaml", ".yml"):
            path = path / f"{model.name}_{mode}_g{gamma1:g}.yaml"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StartupError(f"out {out!r}: cannot create the directory: {exc}") from None
        log = self.get_logger()
        memory_limit, order, gain_threshold = self._engine_options()
        log.info(f"computing the {mode} design of {model.name} for gamma1 = {gamma1:g} ...")
        # The engines (cvxpy, scipy.optimize) only here: a node given a design file starts without them.
        from .engine import design_active
        from .hybrid import design_hybrid
        from .passive import design_passive

        try:
            if mode == "active":
                result = design_active(model, gamma1, memory_limit=memory_limit, log=self._log, **order)
            elif mode == "passive":
                check_passive_order(order["reduced_order"])
                result = design_passive(model, gamma1)
            else:
                result = design_hybrid(model, gamma1, progress=self._progress, memory_limit=memory_limit,
                                       log=self._log, gain_threshold=gain_threshold, **order)
        except EngineOptionError as exc:  # refused up front (too large for memory_limit, reduced_order not applicable)
            raise StartupError(exc.phrase()) from None  # by the engine's names: those of this node's parameters
        except ModelError as exc:
            raise StartupError(str(exc)) from None
        summary = summary_dict(result)
        summary["margins"] = design_margins(model, result.p, result.controller, result.gamma1,
                                            self._margin_rate(model))
        save_design(path, summary, model, result.history)
        write_ros_params(path.with_name(path.stem + ".params.yaml"), summary, path)
        log.info(f"design {summary['design_id']} computed in {result.wall_s:.1f} s "
                 f"({result.iterations} iterations), written to {path}")
        if summary.get("control_required"):
            raise ControlRequiredError(
                f"control is required: no passive design in the box meets gamma1 = {gamma1:g}; the smallest "
                f"gamma1 a passive design meets is {summary['gamma1_passive_min']:.6g} (written to {path})")
        return load_design(path), path.resolve()

    def _margin_rate(self, model: Any) -> float:  # noqa: ANN401
        """Rate (Hz) of the margins: ``sample_rate``, else the model file's (the testbed's rate for it)."""
        return float(self.start["sample_rate"]) or float(model.testbed_sample_rate)

    def _engine_options(self) -> tuple[float | None, dict[str, Any], float]:
        """``memory_limit`` (bytes; ``None`` = the engine's default), the order options (``reduced_order``,
        ``order_tol``, ``order_budget``: the engine checks them, :mod:`hybrid_design.order`) and
        ``gain_threshold`` for the engine."""
        memory_limit = float(self.start["memory_limit"]) or None
        order = {"reduced_order": str(self.start["reduced_order"]), "order_tol": float(self.start["order_tol"]),
                 "order_budget": float(self.start["order_budget"])}
        return memory_limit, order, float(self.start["gain_threshold"])

    def _log(self, message: str) -> None:
        """The engine's ``log`` callable: its messages in this node's log."""
        self.get_logger().info(message)

    def _progress(self, e: dict[str, Any]) -> None:
        if not self.context.ok():  # SIGINT/SIGTERM during the hybrid iteration: stop at the next iteration
            raise KeyboardInterrupt
        self.get_logger().info(
            f"iteration {e['iteration']}: bound {e['energy_bound']:.6g}, energy {e['energy_true']:.6g}, "
            f"||T1||inf {e['hinf_true']:.5g}, {e['time_s']:.2f} s, p {e['p']}")

    @staticmethod
    def _summary(d: Design) -> dict[str, Any]:
        """The design file's summary with the keys :func:`ros_params` needs (NaN where the file lacks them)."""
        s = dict(d.data)
        s.update(design_id=d.design_id, gamma1=d.gamma1, model=d.model.name, p=d.model.p_to_dict(d.p),
                 controller=controller_to_dict(d.controller, d.inputs, d.outputs))
        for key in ("energy_bound", "energy_true", "hinf_true"):
            s[key] = _number(s.get(key))
        s["mode"] = str(s.get("mode", ""))
        return s

    # --- parameters -------------------------------------------------------------------------------

    def _declare_design_parameters(self) -> None:
        d, s = self.design, self.summary
        values: dict[str, Any] = dict(self.ros["structure_sim"]["ros__parameters"])
        values.pop("design_file", None)
        values.update({k: v for k, v in self.ros["active_controller"]["ros__parameters"].items()
                       if k in CONTROLLER_PARAMS})
        values.update(energy_bound=s["energy_bound"], energy_true=s["energy_true"], hinf_true=s["hinf_true"],
                      design_id=d.design_id, inputs=list(d.inputs), outputs=list(d.outputs),
                      margins=json.dumps(s["margins"], sort_keys=True))
        ro = ParameterDescriptor(read_only=True, description="describes the loaded design")
        for name, raw in values.items():
            value, typ = _typed(name, raw)
            if isinstance(value, list) and not value:  # an empty array: rclpy cannot infer (or keep) its type
                self.declare_parameter(name, typ)
                self.set_parameters([Parameter(name, typ, value)])
            else:
                self.declare_parameter(name, value, ro, ignore_override=True)
        # start-up inputs that also describe the design: set to the design's values
        self.set_parameters([Parameter("gamma1", Parameter.Type.DOUBLE, float(d.gamma1)),
                             Parameter("mode", Parameter.Type.STRING, s["mode"]),
                             Parameter("model", Parameter.Type.STRING, d.model.name),
                             Parameter("design_file", Parameter.Type.STRING, str(self.design_path))])

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        names = [p.name for p in params if p.name != "use_sim_time"]
        if names:
            return SetParametersResult(successful=False, reason=f"{', '.join(names)}: read only (they describe the "
                                       "loaded design; restart the node with another design_file to change it)")
        return SetParametersResult(successful=True)

    # --- pushing ----------------------------------------------------------------------------------

    def _on_push(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.targets:
            response.success, response.message = False, "nothing to push to (push_to_sim and push_to_controller empty)"
            return response
        self.push_requested = True
        response.success = True
        response.message = (f"push of design {self.design.design_id} to "
                            f"{', '.join(t.node_name for t in self.targets)} scheduled (outcome in the log and "
                            f"on {contract.PUSH_STATUS}); "
                            f"previous push: {self.last_push}")
        return response

    def push(self, executor: Executor) -> bool:
        """Push to every target; call from ``main`` only (spins ``executor`` until answered or timed out).
        Logs one line per target and publishes the outcome on ``contract.PUSH_STATUS``."""
        self.push_requested = False
        if not self.targets:
            self.publish_status()
            return True
        log = self.get_logger()
        for t in self.targets:
            t.ok, t.outcome, t.state, t.reason = False, "", UNAVAILABLE, ""
        pending: list[tuple[PushTarget, Any]] = []

        def call_ready() -> bool:  # call each target as soon as its service is there
            for t in self.targets:
                if all(t is not c for c, _ in pending) and t.client.service_is_ready():
                    pending.append((t, t.client.call_async(t.request())))
            return len(pending) == len(self.targets)

        _spin_until(executor, call_ready, self.push_timeout)
        for t in self.targets:
            if all(t is not c for c, _ in pending):
                t.reason = (f"{t.node_name}/set_parameters_atomically not available within {self.push_timeout:g} s "
                            f"(is the {t.what} node running?)")
                t.outcome = t.reason
        if pending:
            _spin_until(executor, lambda: all(f.done() for _, f in pending), self.push_timeout)
        for t, f in pending:
            if not f.done():
                t.client.remove_pending_request(f)
                t.reason = f"no answer within {self.push_timeout:g} s"
                t.outcome = f"{t.node_name}: {t.reason}"
                continue
            res = f.result().result if f.result() is not None else None
            if res is None:
                t.reason = "the service call failed"
                t.outcome = f"{t.node_name}: {t.reason}"
            elif res.successful:
                t.ok, t.state, t.reason = True, ACCEPTED, res.reason
                t.outcome = f"{t.node_name}: accepted" + (f" ({res.reason})" if res.reason else "")
            else:
                t.state, t.reason = REJECTED, res.reason or "(no reason given)"
                t.outcome = f"{t.node_name}: rejected: {t.reason}"
        for t in self.targets:
            text = f"push of design {self.design.design_id} ({STATUS_KEY[t.what]}) to {t.outcome}"
            if t.ok:
                log.info(text)
            else:
                log.warning(text)
        self.last_push = "; ".join(t.outcome for t in self.targets)
        self.publish_status()
        return all(t.ok for t in self.targets)

    def publish_status(self) -> dict[str, Any]:
        """Publish (latched) and return the outcome of the last push (``contract.PUSH_STATUS``)."""
        status = push_status(self.design.design_id, self.targets, self.skipped, self.run_id)
        self.pub_status.publish(String(data=json.dumps(status)))
        return status


def push_status(design_id: str, targets: list[PushTarget], skipped: dict[str, str], run_id: str = ""
                ) -> dict[str, Any]:
    """The JSON of ``contract.PUSH_STATUS`` after a push: ``{"design_id", "complete", "targets": {"p", "K"},
    "run_id"}``; each target ``{"node", "state", "reason"}``; ``complete``: every target not skipped answered
    (accepted or rejected); ``run_id``: the node's run (``contract.RUN_ID_KEY``, '' without one)."""
    out: dict[str, dict[str, str]] = {}
    for key, why in skipped.items():
        out[key] = {"node": "", "state": SKIPPED, "reason": why}
    for t in targets:
        out[STATUS_KEY[t.what]] = {"node": t.node_name, "state": t.state or UNAVAILABLE, "reason": t.reason}
    complete = all(v["state"] in (ACCEPTED, REJECTED) for v in out.values() if v["state"] != SKIPPED)
    return {"design_id": design_id, "complete": complete, "targets": {k: out[k] for k in ("p", "K") if k in out},
            contract.RUN_ID_KEY: run_id}


def _spin_until(executor: Executor, cond: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        left = end - time.monotonic()
        if left <= 0 or not executor.context.ok():
            return cond()
        executor.spin_once(timeout_sec=min(0.1, left))
    return True


def _push_if_requested(node: HybridDesignNode, executor: Executor) -> None:
    if node.push_requested:
        node.push(executor)


def main(args: list[str] | None = None) -> int:
    """Entry point ``hybrid-design-node``; returns the exit code (0 on SIGINT/SIGTERM, 2 invalid parameter, 3
    ``gamma1`` cannot be met, 4 solver or verification failure; ``--help``: the parameter table)."""
    parse_node_command_line(node_argument_parser("hybrid-design-node", __doc__.splitlines()[0],
                                                 DESIGN_NODE_PARAMETERS), args)
    return run_node(HybridDesignNode, contract.NODE_DESIGN, args,
                    startup_errors=(ModelError, ParameterException, ValueError),
                    error_codes=(((InfeasibleGammaError, ControlRequiredError), ExitCode.INFEASIBLE),
                                 ((SynthesisError, DesignError), ExitCode.SOLVER_OR_INCOMPLETE)),
                    between_spins=_push_if_requested)


if __name__ == "__main__":
    sys.exit(main())
