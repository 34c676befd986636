"""hybrid_common.atomic_files: a file is replaced whole or left as it was."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hybrid_common.atomic_files import atomic_open, write_json_atomically


def test_json_written_whole_with_nan_and_sorted_keys(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    write_json_atomically(path, {"b": 1, "a": math.nan}, sort_keys=True)
    text = path.read_text()
    assert text.index('"a"') < text.index('"b"') and math.isnan(json.loads(text)["a"])
    write_json_atomically(path, {"c": 2})
    assert json.loads(path.read_text()) == {"c": 2} and list(tmp_path.iterdir()) == [path]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "record.npz"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_open(path, "wb") as fh:
        fh.write(b"half")
        raise RuntimeError("writer failed")
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]
    with pytest.raises(ValueError, match="mode"), atomic_open(path, "a"):
        pass
