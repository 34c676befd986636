"""Facts of a finished run, read from what the children wrote."""

from __future__ import annotations

import contextlib
import json
import re
from typing import Any


def bridge_log_facts(daq_text: str, bridge_text: str) -> dict[str, Any]:
    """The facts of :func:`sim_log_facts` from the fake DAQ's and the bridge's exit summaries."""
    out: dict[str, Any] = {}
    for line in daq_text.splitlines():
        if line.startswith("fake_daq summary: "):
            with contextlib.suppress(ValueError, KeyError, TypeError, IndexError):
                d = json.loads(line.split(": ", 1)[1])
                out["sim_samples"], out["lockstep_timeouts"] = int(d["samples"]), int(d["lockstep_timeouts"])
    for line in bridge_text.splitlines():
        if line.startswith("testbed_bridge summary: "):
            with contextlib.suppress(ValueError, KeyError, TypeError, IndexError):
                c = json.loads(line.split(": ", 1)[1])["commands"]
                out["commands_accepted"], out["commands_malformed"], out["commands_clipped"] = (
                    int(c["accepted"]), int(c["malformed"]), int(c["clipped"]))
    return out


def sim_log_facts(text: str) -> dict[str, Any]:
    """Samples, lock-step timeouts and command counters from the sim's log."""
    out: dict[str, Any] = {}
    m = re.search(r"record finished: (\d+) samples.*?lockstep timeouts (\d+)", text)
    if m:
        out["sim_samples"] = int(m.group(1))
        out["lockstep_timeouts"] = int(m.group(2))
    m = re.search(r"commands accepted (\d+), malformed (\d+), clipped (\d+)", text)
    if m:
        out["commands_accepted"], out["commands_malformed"], out["commands_clipped"] = map(int, m.groups())
    return out



_PUSH_OK_P = re.compile(r"push of design \S+ \(p\) to \S*structure_sim: accepted")
_PUSH_OK_K = re.compile(r"push of design \S+ \(K\) to \S*active_controller: accepted")
_PUSH_BAD = re.compile(r"push of design \S+ \((p|K)\) to .*(rejected|not available|no answer|failed).*")


def design_log_pushes(text: str, push_p: bool = True) -> tuple[str, bool]:
    """(failed push line or '', both pushes accepted) from the design node's log; ``push_p`` False: K only."""
    m = _PUSH_BAD.search(text)
    if m:
        return m.group(0), False
    return "", bool((_PUSH_OK_P.search(text) or not push_p) and _PUSH_OK_K.search(text))
