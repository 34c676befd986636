"""The engine's options and the errors about them, as data each front end phrases in its own terms.

The engine (:mod:`hybrid_design.engine`, :mod:`~hybrid_design.sizing`, :mod:`~hybrid_design.reduction`) takes
``memory_limit``, ``reduced_order``, ``gain_threshold``, ``order_tol`` and ``order_budget``
(:mod:`hybrid_design.order`).  ``hybrid-design`` sets them with flags
(:data:`hybrid_design.cli.OPTION_FLAGS`), the design node with parameters of the same names as the options.  An
:class:`EngineOptionError` carries which option, what is wrong with it, the limit and a hint; the hint may
name other options as ``{memory_limit}``-style fields, filled in by :meth:`EngineOptionError.phrase`.
"""

from __future__ import annotations

from collections.abc import Mapping

from hybrid_common.model import ModelError

MEMORY_LIMIT = "memory_limit"
REDUCED_ORDER = "reduced_order"
GAIN_THRESHOLD = "gain_threshold"
ORDER_TOL = "order_tol"
ORDER_BUDGET = "order_budget"
#: Every engine option, by the name the engine (and the design node's parameters) give it.
ENGINE_OPTIONS = (MEMORY_LIMIT, REDUCED_ORDER, GAIN_THRESHOLD, ORDER_TOL, ORDER_BUDGET)


class EngineOptionError(ModelError):
    """An engine option the engine refuses.

    ``option``: one of :data:`ENGINE_OPTIONS`; ``problem``: what is wrong, with the value (e.g. ``must be an
    integer in [1, 5] (modes kept), got 7``); ``limit``: the bound that was crossed, in the option's unit, when
    there is one; ``hint``: what to do, naming options as ``{memory_limit}``, ``{reduced_order}`` ...
    ``str()`` names the options by their engine names.
    """

    def __init__(self, option: str, problem: str, limit: float | None = None, hint: str = "") -> None:
        if option not in ENGINE_OPTIONS:
            raise ValueError(f"option: must be one of {ENGINE_OPTIONS}, got {option!r}")
        self.option, self.problem, self.limit, self.hint = option, problem, limit, hint
        super().__init__(self.phrase())

    def __reduce__(self) -> tuple:
        """Pickle by the fields (a sweep point's error comes back from a Dask worker)."""
        return type(self), (self.option, self.problem, self.limit, self.hint)

    def phrase(self, names: Mapping[str, str] | None = None) -> str:
        """The message with each option called ``names[option]`` (default: its engine name)."""
        called = {o: o for o in ENGINE_OPTIONS} | dict(names or {})
        text = f"{called[self.option]}: {self.problem}"
        return f"{text}; {self.hint.format_map(called)}" if self.hint else text
