"""Exit codes of every console script of the suite, as data, and the one start-up error.

:class:`ExitCode` names the codes, :data:`MEANINGS` says what each means and :data:`CONSOLE_SCRIPTS` says, per
console script, which codes it can return and what it returns when SIGINT or SIGTERM stops it once started.  The
README's exit-code tables are :func:`exit_code_tables` (``tests/node/test_exit_codes.py`` checks the README against
it, runs every script and checks the codes it documents).

The signal convention:

* A node (``kind == "node"``: the ROS nodes, and the fake DAQ that stands in for one) ends by a clean shutdown on
  SIGINT or SIGTERM (rclpy's signal handler shuts the context down, the node writes its files and is destroyed)
  and exits 0, as ROS 2 nodes do: ``ros2 launch`` then reports the process as finished cleanly, and a launcher
  that stops its nodes with SIGINT can tell a clean stop from a failure.
* A program with a result (``kind == "tool"``: a design, an evaluation, a testbed run) exits 130 on SIGINT and
  143 on SIGTERM (128 + the signal number, the shell's convention for an interrupted command), after cleaning
  up: its result is incomplete.
"""

from __future__ import annotations

import contextlib
import enum
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import FrameType
from typing import Literal


class ExitCode(enum.IntEnum):
    """Process exit codes of every console script of the suite."""

    OK = 0
    RUNTIME = 1
    INVALID_INPUT = 2
    INFEASIBLE = 3
    SOLVER_OR_INCOMPLETE = 4
    CHECKS_FAILED = 5
    SIGINT = 130
    SIGTERM = 143


#: What each exit code means (the README's first exit-code table).
MEANINGS: dict[ExitCode, str] = {
    ExitCode.OK: "ok; for a node (kind `node` below) also a clean shutdown on SIGINT/SIGTERM",
    ExitCode.RUNTIME: "runtime failure (an unexpected error while running; the message says what)",
    ExitCode.INVALID_INPUT: "invalid input: a model, design, config, argument or parameter (the message names the "
                            "field and the allowed range)",
    ExitCode.INFEASIBLE: "`gamma1` cannot be met (below what any controller reaches; in passive mode: control is "
                         "required)",
    ExitCode.SOLVER_OR_INCOMPLETE: "solver failure, a design that failed its own verification, or a run whose "
                                   "results are incomplete",
    ExitCode.CHECKS_FAILED: "a pre-test check failed (`hybrid-testbed --plant daq`): the run was refused before any "
                            "force was commanded; the `--json` summary's `checks` name the check, its value and "
                            "limit",
    ExitCode.SIGINT: "a program with a result interrupted by SIGINT (Ctrl-C), after cleaning up",
    ExitCode.SIGTERM: "a program with a result interrupted by SIGTERM (the launcher: also SIGHUP), after cleaning "
                      "up",
}


@dataclass(frozen=True)
class ScriptExits:
    """The exit codes of one console script.

    ``kind``: ``"node"`` (runs until stopped; a signal is a normal end) or ``"tool"`` (a program with a result);
    ``codes``: every code it can return; ``on_sigint`` / ``on_sigterm``: the code when that signal stops it once it
    runs (a node: once it is up); ``note``: anything else a user needs to know.
    """

    kind: Literal["tool", "node"]
    codes: tuple[ExitCode, ...]
    on_sigint: ExitCode
    on_sigterm: ExitCode
    note: str = ""


_E = ExitCode
_NODE = (_E.OK, _E.RUNTIME, _E.INVALID_INPUT)

#: Every console script of the suite (the ``console_scripts`` of the five ``setup.py`` files) and its exit codes.
CONSOLE_SCRIPTS: dict[str, ScriptExits] = {
    "hybrid-design": ScriptExits("tool", (_E.OK, _E.RUNTIME, _E.INVALID_INPUT, _E.INFEASIBLE,
                                          _E.SOLVER_OR_INCOMPLETE, _E.SIGINT, _E.SIGTERM), _E.SIGINT, _E.SIGTERM),
    "hybrid-design-node": ScriptExits("node", (*_NODE, _E.INFEASIBLE, _E.SOLVER_OR_INCOMPLETE), _E.OK, _E.OK,
                                      "3 and 4 only for a design it computes at start-up"),
    "structure-sim": ScriptExits("node", _NODE, _E.OK, _E.OK, "0 also at the end of the record (`exit_on_end`)"),
    "testbed-bridge": ScriptExits("node", _NODE, _E.OK, _E.OK),
    "fake-daq": ScriptExits("node", (*_NODE, _E.SIGINT, _E.SIGTERM), _E.OK, _E.OK,
                            "no ROS, stops as a node: 0 at the end of the record and on a signal once it has "
                            "started (printed `fake_daq: model ...`; the summary and files are written); 130 / 143 "
                            "on a signal while it starts"),
    "active-controller": ScriptExits("node", _NODE, _E.OK, _E.OK),
    "hybrid-testbed": ScriptExits("tool", tuple(_E), _E.SIGINT, _E.SIGTERM,
                                  "1 when a child node failed; 4 also when the plant's record of the run is "
                                  "incomplete; 5 when a pre-test check refused a DAQ-mode run"),
    "hybrid-evaluate": ScriptExits("tool", (_E.OK, _E.RUNTIME, _E.INVALID_INPUT, _E.SOLVER_OR_INCOMPLETE, _E.SIGINT,
                                            _E.SIGTERM), _E.SIGINT, _E.SIGTERM),
    "hybrid-identify": ScriptExits("tool", (_E.OK, _E.RUNTIME, _E.INVALID_INPUT, _E.SOLVER_OR_INCOMPLETE, _E.SIGINT,
                                            _E.SIGTERM), _E.SIGINT, _E.SIGTERM, "4 when the fit gives no finite model"),
    "hybrid-record": ScriptExits("node", (*_NODE, _E.SOLVER_OR_INCOMPLETE), _E.OK, _E.OK,
                                 "the MCAP file is finished on SIGINT/SIGTERM; 0 only when nothing was lost: 4 when "
                                 "messages were lost (counted per topic from the publication sequence numbers), 1 "
                                 "on a write error (disk full: the file holds what was flushed), 2 also when "
                                 "another recorder holds the output file"),
    "hybrid-control-host": ScriptExits("node", _NODE, _E.OK, _E.OK,
                                       "0 also at the plant's normal end (`exit_on_end`)"),
    "hybrid-live": ScriptExits("node", _NODE, _E.OK, _E.OK,
                               "also `--replay FILE.mcap` (no ROS); 2 for an address in use (docs/live.md)"),
}


def exit_code_tables() -> str:
    """The README's exit-code tables (markdown): the meaning of each code, then the codes of each console script."""
    lines = ["| code | meaning |", "|---|---|"]
    lines += [f"| {int(code)} | {text} |" for code, text in MEANINGS.items()]
    lines += ["", "| console script | kind | exit codes | SIGINT / SIGTERM once running | note |",
              "|---|---|---|---|---|"]
    for name, ex in CONSOLE_SCRIPTS.items():
        codes = ", ".join(str(int(c)) for c in ex.codes)
        lines.append(f"| `{name}` | {ex.kind} | {codes} | {int(ex.on_sigint)} / {int(ex.on_sigterm)} | "
                     f"{ex.note or '—'} |")
    return "\n".join(lines) + "\n"


class StartupError(ValueError):
    """A node or program cannot start with the given parameters/input; the message names the field and the
    allowed range.  ``run_node`` prints it as ``<node>: <message>`` and exits with ``ExitCode.INVALID_INPUT``."""


# -- stop signals of the programs with a result (kind "tool") --------------------------------------------------
class Interrupted(KeyboardInterrupt):
    """The program was stopped by a signal (``signum``: SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(f"signal {signum}")
        self.signum = int(signum)


def interrupted_exit_code(signum: int) -> ExitCode:
    """The exit code of a program stopped by ``signum``: 130 for SIGINT, 143 for SIGTERM (and SIGHUP, a request
    to terminate as well)."""
    return ExitCode.SIGINT if signum == signal.SIGINT else ExitCode.SIGTERM


def signal_name(signum: int) -> str:
    """``SIGINT``, ``SIGTERM``, ..."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def raise_interrupted(signum: int, _frame: FrameType | None) -> None:
    """Signal handler: raise :class:`Interrupted` (a ``KeyboardInterrupt``) so SIGTERM/SIGHUP unwind like Ctrl-C."""
    raise Interrupted(signum)


@contextlib.contextmanager
def interrupt_on_terminate() -> Iterator[None]:
    """Within the block SIGTERM and SIGHUP raise :class:`Interrupted`, and SIGINT raises ``KeyboardInterrupt`` even
    when the process inherited it ignored (a program started with ``&`` from a script without job control: Python
    then leaves SIGINT ignored, and ``kill -INT`` would be lost); the previous handlers come back after it.  Outside
    the main thread (where Python runs no signal handlers) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, raise_interrupted) for sig in (signal.SIGTERM, signal.SIGHUP)}
    old[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def exit_interrupted(exc: KeyboardInterrupt, say: Callable[[str], None]) -> ExitCode:
    """Tell ``say`` which signal interrupted the program (the one in ``exc``; a bare ``KeyboardInterrupt``: SIGINT)
    and return the exit code."""
    signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
    code = interrupted_exit_code(signum)
    say(f"interrupted by {signal_name(signum)} (exit {int(code)})")
    return code


def stderr_say(prog: str) -> Callable[[str], None]:
    """``say`` for :func:`exit_interrupted`: one line ``prog: message`` on stderr."""
    return lambda message: print(f"{prog}: {message}", file=sys.stderr)


#: A failure a tool turns into an exit code: ``(exception types, handler(exception) -> exit code)``.
ToolFailure = tuple[tuple[type[BaseException], ...], Callable[[BaseException], int]]


def say_failure(prog: str, code: ExitCode, prefix: str = "") -> Callable[[BaseException], int]:
    """A :data:`ToolFailure` handler that prints ``prog: <prefix><exception>`` on stderr and returns ``code``."""
    def handle(exc: BaseException) -> int:
        print(f"{prog}: {prefix}{exc}", file=sys.stderr)
        return code
    return handle


def run_tool(prog: str, body: Callable[[], int], failures: tuple[ToolFailure, ...] = ()) -> int:
    """The ``main`` of a program with a result: ``body()`` with SIGTERM/SIGHUP unwinding like Ctrl-C (exit
    130/143 after cleaning up, no traceback); an exception of ``failures`` (first match) becomes its handler's exit
    code; any other propagates."""
    try:
        with interrupt_on_terminate():
            return body()
    except KeyboardInterrupt as exc:
        return exit_interrupted(exc, stderr_say(prog))
    except Exception as exc:  # noqa: BLE001 - matched against the tool's table, re-raised otherwise
        for types, handle in failures:
            if isinstance(exc, types):
                return handle(exc)
        raise
