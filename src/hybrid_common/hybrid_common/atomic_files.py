"""Files written whole or not at all: a temporary file in the same directory, fsync, then ``os.replace``.

A reader (a test, a supervisor polling a summary file) sees either the old file or the complete new one, and
after a crash the new content is on disk once the call has returned.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary sibling of ``path`` for writing (``mode`` ``'w'`` or ``'wb'``); on a clean exit flush,
    fsync and rename it over ``path``; on an exception remove it and leave ``path`` as it was."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomically(path: str | Path, data: Any, sort_keys: bool = False) -> None:  # noqa: ANN401
    """Write ``data`` as JSON (indent 1; NaN allowed) to ``path`` through :func:`atomic_open`."""
    with atomic_open(path) as fh:
        json.dump(data, fh, indent=1, sort_keys=sort_keys, allow_nan=True)
