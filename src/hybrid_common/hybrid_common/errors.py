"""One exit-code table and one start-up error for every program of the suite (documented in the README).

| code | meaning |
|---|---|
| 0 | ok |
| 1 | runtime failure (an unexpected error while running; the message says what) |
| 2 | invalid input: a model, design, config, argument or parameter (the message names the field and range) |
| 3 | ``gamma1`` cannot be met (below what any controller reaches; in passive mode: control is required) |
| 4 | solver failure, a design that failed its own verification, or a run whose results are incomplete |
| 130 | interrupted (SIGINT); 143 for SIGTERM (128 + signal number, the shell's convention) |
"""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    """Process exit codes of every console script of the suite."""

    OK = 0
    RUNTIME = 1
    INVALID_INPUT = 2
    INFEASIBLE = 3
    SOLVER_OR_INCOMPLETE = 4
    SIGINT = 130
    SIGTERM = 143


class StartupError(ValueError):
    """A node or program cannot start with the given parameters/input; the message names the field and the
    allowed range.  ``run_node`` prints it as ``<node>: <message>`` and exits with ``ExitCode.INVALID_INPUT``."""
