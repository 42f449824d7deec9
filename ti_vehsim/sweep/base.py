"""What every sweep module shares: the sweep error, the location an error names (file:line: key)
and the size limits of a sweep."""

from __future__ import annotations

import gc
from contextlib import contextmanager
from pathlib import Path

from ..config.inputs import shown_path
from ..config.load import ConfigError

# runs of one sweep: its plan is expanded a chunk at a time, but the bookkeeping of which runs are
# done, the manifest's chunk records and the results table grow with it
MAX_RUNS = 5_000_000
MAX_VALUES = 50_000_000  # design points x factors (the unit-cube samples and factor columns)
MAX_LEVELS = 1_000_000  # discrete levels of all factors together
MAX_ITEMS = 100  # scenes, factors, derived parameters and constraints of one sweep


class SweepError(ConfigError):
    """A sweep-level problem (design, store, resume, resources): printed as one message, exit 2."""


def location(file: Path, lines: dict, loc: tuple) -> str:
    """``file:line`` of the key at ``loc`` (or of the nearest key above it that has a line)."""
    for n in range(len(loc), -1, -1):
        if tuple(loc[:n]) in lines:
            return f"{shown_path(file)}:{lines[tuple(loc[:n])]}"
    return shown_path(file)


def key_text(loc: tuple) -> str:
    s = ""
    for p in loc:
        s += f"[{p}]" if isinstance(p, int) else ("." if s else "") + str(p)
    return s


def error_at(file: Path, lines: dict, loc: tuple, msg: str) -> SweepError:
    """The :class:`SweepError` ``file:line: key: msg`` of the sweep file's key at ``loc``."""
    return SweepError(f"{location(file, lines, loc)}: {key_text(loc)}: {msg}")


@contextmanager
def no_cycle_collection():
    """Python's cyclic garbage collector paused over a loop that makes many small objects with no
    cycles (the runs' override dicts and their validation: reference counting frees them). Its full
    collections otherwise walk every object of the process (Taichi's, pandas', ...): 60 ms each, one
    every second 10 000-run sweep in the design's scan; validating 10 000 runs one by one took 2.86 s
    with them and 2.04 s without. Nested uses are fine; collection resumes when the outermost ends."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
