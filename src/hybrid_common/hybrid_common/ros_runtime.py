"""The one spin loop every node of the suite uses (SingleThreadedExecutor, signal-safe).

rclpy's signal handler shuts the context down on SIGINT/SIGTERM; when that happens while ``spin_once`` is
waiting, rclpy raises (``ExternalShutdownException``, ``KeyboardInterrupt``, or an ``RCLError`` from the wait
set).  All of them mean "exit normally" once the context is no longer ok.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import rclpy
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from .dds_profile import configure_process
from .errors import CONSOLE_SCRIPTS, ExitCode, StartupError
from .params import Param


def clock_now_ns(clock: Clock) -> int:
    """``clock.now().nanoseconds`` without building an ``rclpy.time.Time`` (~4 us a call, twice per sample on the
    hot path): a ROS clock not on simulation time and a system clock read the system clock (``CLOCK_REALTIME``, as
    rcl does), here read directly (``time.time_ns``); any other clock (simulation time, steady) through ``now()``."""
    if isinstance(clock, ROSClock):
        if not clock.ros_time_is_active:
            return time.time_ns()
    elif clock.clock_type == ClockType.SYSTEM_TIME:
        return time.time_ns()
    return clock.now().nanoseconds

def node_argument_parser(prog: str, summary: str, parameters: Sequence[Param], epilog: str = "",
                         description: str = "") -> argparse.ArgumentParser:
    """The command line of node ``prog`` (its console script name) in front of its ROS arguments: only
    ``-h``/``--help``, which prints ``summary`` (or ``description`` instead), the exit codes of
    ``hybrid_common.errors.CONSOLE_SCRIPTS[prog]``, the parameter table and ``epilog``; every setting is a ROS
    parameter after ``--ros-args``."""
    rows = "\n".join(f"  {p.name} ({p.kind}, default {p.default!r}{', ' + p.unit if p.unit else ''}"
                     f"{', ' + p.range_text() if p.range_text() else ''}): {p.description}" for p in parameters)
    exits = CONSOLE_SCRIPTS.get(prog)
    codes = "" if exits is None else (
        f"\n\nExit codes: {', '.join(str(int(c)) for c in exits.codes)}; SIGINT / SIGTERM once running: "
        f"{int(exits.on_sigint)} / {int(exits.on_sigterm)}; 2 for an invalid parameter (named, with its range).")
    return argparse.ArgumentParser(
        prog=prog, formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f"{prog} [-h] [--ros-args -p NAME:=VALUE ... -r __ns:=/NAMESPACE ...]",
        description=(description or summary) + codes,
        epilog=f"ROS parameters (after --ros-args, -p NAME:=VALUE; docs/parameters.md):\n{rows}"
               + (f"\n\n{epilog}" if epilog else ""))


def parse_node_command_line(parser: argparse.ArgumentParser, args: list[str] | None = None) -> None:
    """Parse what comes before ``--ros-args`` in ``args`` (default ``sys.argv``; the program name first) with
    ``parser`` (:func:`node_argument_parser`): ``--help`` prints and exits 0, any other argument exits 2 naming
    it (argparse's ``SystemExit``), before rclpy starts."""
    argv = list(sys.argv if args is None else args)
    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    parser.parse_args(argv[1:cut])

#: The node type a :func:`run_node`/:func:`run_nodes` caller builds (its ``done``/``on_close`` callbacks get it).
NodeT = TypeVar("NodeT", bound=Node)


#: Environment variable: ``0`` turns :func:`clean_stale_shm` off (the test suite sets it: its runs start
#: concurrently, and it cleans once itself before any of them).
SHM_CLEAN_ENV = "HYBRID_SHM_CLEAN"


def clean_stale_shm(env: Mapping[str, str] | None = None) -> str | None:
    """Remove Fast DDS shared-memory files left by killed processes (``/dev/shm/fastrtps_*``), with Fast DDS's
    own clean-up (the ``fastdds shm clean`` tool shipped beside the interpreter: a port or segment whose lock
    file no process holds is a zombie).  Live ports and segments are locked by their owners and are kept.

    Only safe while no other Fast DDS process is starting: a port that a starting participant has created but not
    yet locked looks like a zombie, and the tool, holding its lock file for a moment, makes the participant's own
    lock fail ("open_and_lock_file failed") or deletes the port under it, and the participants then never discover
    each other.  So the launcher runs it once before it starts any node, never a node itself; ``env``
    (:data:`SHM_CLEAN_ENV` ``=0``) turns it off.

    Returns the tool's one-paragraph report, or ``None`` when turned off, the tool is not installed or not
    applicable.
    """
    tool = Path(sys.prefix) / "tools" / "fastdds" / "shm" / "clean.py"
    if (env is not None and env.get(SHM_CLEAN_ENV, "1") == "0") or os.name != "posix" or not tool.is_file() \
            or not Path("/dev/shm").is_dir():
        return None
    try:
        spec = importlib.util.spec_from_file_location("_fastdds_shm_clean", tool)
        if spec is None or spec.loader is None:
            return None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            module.Clean().run()
        return out.getvalue()
    except Exception:  # never let a clean-up failure stop a run from starting
        return None


def make_executor(events: bool = False) -> Executor:
    """A SingleThreadedExecutor, or rclpy's EventsExecutor when ``events`` (never a multi-threaded one: it delays
    messages by seconds here)."""
    if events:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin_until_shutdown(executor: Executor, done: Callable[[], bool] | None = None,
                        timeout_sec: float = 0.1, between_spins: Callable[[], None] | None = None) -> None:
    """``spin_once`` until rclpy shuts down (SIGINT/SIGTERM) or ``done()`` is true, calling ``between_spins()``
    before each (outside every callback, so it may spin the executor itself); never raises for a signal."""
    try:
        while rclpy.ok() and not (done is not None and done()):
            if between_spins is not None:
                between_spins()
            executor.spin_once(timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # a signal that shut the context down between ok() and the wait set
        if rclpy.ok():
            raise


def run_node(make_node: Callable[[], NodeT], name: str, args: list[str] | None = None, *,
             startup_errors: tuple[type[BaseException], ...] = (), startup_code: int = ExitCode.INVALID_INPUT,
             error_codes: Sequence[tuple[tuple[type[BaseException], ...], int]] = (),
             done: Callable[[NodeT], bool] | None = None, linger_s: float = 0.0,
             on_close: Callable[[NodeT], None] | None = None,
             events_executor: bool | Callable[[NodeT], bool] = False,
             between_spins: Callable[[NodeT, Executor], None] | None = None) -> int:
    """The ``main()`` of every node of the suite; returns the process exit code.

    DDS on loopback and shared memory only (the suite's Fast DDS profile,
    :func:`hybrid_common.dds_profile.configure_process`) unless the caller's environment opens it; ``rclpy.init``
    (no shared-memory clean-up: :func:`clean_stale_shm`, the launcher's); the node on a SingleThreadedExecutor
    until SIGINT/SIGTERM (exit 0) or ``done(node)`` (then ``linger_s`` more seconds so the last reliable messages
    go out); a :class:`StartupError` or ``startup_errors`` exception is printed as ``name: message`` and
    gives ``startup_code``; ``on_close(node)`` then ``destroy_node`` and ``try_shutdown`` always run.

    ``events_executor`` (or a function of the node deciding it): spin on rclpy's EventsExecutor instead (about
    a quarter of the CPU per received message, ``benchmarks/bench_cdr.py``), driven by the same ``spin_once``
    loop so SIGINT/SIGTERM still end it.  ``error_codes`` and ``between_spins``: as :func:`run_nodes`.
    """
    events = (lambda nodes: events_executor(nodes[0])) if callable(events_executor) else events_executor
    return run_nodes(lambda: [make_node()], name, args, startup_errors=startup_errors, startup_code=startup_code,
                     error_codes=error_codes,
                     done=(lambda nodes: done(nodes[0])) if done is not None else None, linger_s=linger_s,
                     on_close=(lambda nodes: on_close(nodes[0])) if on_close is not None else None,
                     events_executor=events,
                     between_spins=(lambda nodes, ex: between_spins(nodes[0], ex)) if between_spins else None)


def run_nodes(make_nodes: Callable[[], list[NodeT]], name: str, args: list[str] | None = None, *,
              startup_errors: tuple[type[BaseException], ...] = (), startup_code: int = ExitCode.INVALID_INPUT,
              error_codes: Sequence[tuple[tuple[type[BaseException], ...], int]] = (),
              done: Callable[[list[NodeT]], bool] | None = None, linger_s: float = 0.0,
              on_close: Callable[[list[NodeT]], None] | None = None,
              events_executor: bool | Callable[[list[NodeT]], bool] = False,
              between_spins: Callable[[list[NodeT], Executor], None] | None = None) -> int:
    """:func:`run_node` for several nodes in one process (a composition, ``hybrid_testbed.control_host``): all on
    one executor; ``make_nodes`` must destroy the nodes it made before raising; ``done``/``on_close`` get the list
    (``on_close`` runs before every ``destroy_node``).

    ``error_codes``: ``((exception types, exit code), ...)``, looked up first to last before ``startup_errors``
    (each printed as ``name: message``); ``between_spins(nodes, executor)`` runs before every ``spin_once``,
    outside any callback (the design node's pushes spin the executor until their answers arrive).  An exception
    raised after a signal shut the context down (e.g. inside a long start-up computation) is the signal's: exit 0.
    """
    configure_process(os.environ)  # loopback + shared memory only unless the environment opens it (dds_profile)
    rclpy.init(args=args)
    nodes: list[NodeT] = []
    executor: Executor | None = None
    code: int = ExitCode.OK
    coded = tuple(t for types, _ in error_codes for t in types)
    caught_at_startup: tuple[type[BaseException], ...] = (*coded, StartupError, *startup_errors)
    try:
        nodes = make_nodes()
        executor = make_executor(events_executor(nodes) if callable(events_executor) else events_executor)
        for node in nodes:
            executor.add_node(node)
        finished = (lambda: done(nodes)) if done is not None else None
        each = (lambda: between_spins(nodes, executor)) if between_spins is not None else None
        spin_until_shutdown(executor, finished, between_spins=each)
        if linger_s > 0 and finished is not None and finished():
            end = time.monotonic() + linger_s
            spin_until_shutdown(executor, lambda: time.monotonic() >= end, 0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except caught_at_startup as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        code = next((c for types, c in error_codes if isinstance(exc, types)), startup_code)
    except Exception:
        if rclpy.ok():
            raise
    finally:
        if nodes:
            try:
                if on_close is not None:
                    on_close(nodes)
            finally:
                if executor is not None:  # its callbacks torn down first: rclpy's EventsExecutor aborts the
                    with contextlib.suppress(Exception):  # process when destroyed with callbacks still registered
                        executor.shutdown(timeout_sec=1.0)
                for node in nodes:
                    node.destroy_node()
        rclpy.try_shutdown()
    return code


def refuse_undeclared_parameters(node: Node) -> None:
    """Make a set-parameters request for an undeclared parameter fail naming it (rclpy's own refusal says
    ``undeclared parameter(s): []``): a pre-set callback raising ``ParameterNotDeclaredException(names)``."""
    from rclpy.exceptions import ParameterNotDeclaredException

    def check(params: list[Any]) -> list[Any]:
        unknown = [p.name for p in params if not node.has_parameter(p.name)]
        if unknown:
            raise ParameterNotDeclaredException(unknown)
        return params

    node.add_pre_set_parameters_callback(check)
