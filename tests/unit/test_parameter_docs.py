"""docs/parameters.md matches the nodes' parameter tables, and every table is well formed."""

from __future__ import annotations

from pathlib import Path

import pytest
from hybrid_common.params import check

from hybrid_testbed import parameter_docs

DOC = Path(__file__).resolve().parents[2] / "docs" / "parameters.md"


def test_document_matches_the_tables():
    assert DOC.read_text() == parameter_docs.render(), (
        "docs/parameters.md is out of date: run python -m hybrid_testbed.parameter_docs --write docs/parameters.md")


@pytest.mark.parametrize("title,table", parameter_docs.SECTIONS, ids=[s[0].split()[0] for s in parameter_docs.SECTIONS])
def test_tables_are_well_formed(title, table):
    names = [p.name for p in table]
    assert len(names) == len(set(names)), f"{title}: duplicate parameter names"
    for p in table:
        assert p.description.strip(), f"{title}: {p.name} has no description"
        value, reason = check(p, p.default)
        assert reason is None, f"{title}: the default of {p.name} is outside its own range: {reason}"
        if p.kind in ("int", "float") and p.low is not None:
            below = p.low - max(1.0, abs(p.low))
            if not (p.zero_means and below == 0):
                assert check(p, below)[1] is not None, f"{title}: {p.name} accepts {below} below its range"
