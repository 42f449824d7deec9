"""Expansion of a sweep into runs: design point x replicate x scene, with derived parameters,
constraints, seeds and the override set each run is loaded with.

``run_id`` = (point x replicates + replicate) x scenes + scene index, so the first N runs (``--limit``)
cover the first design points on every scene. Each replicate r has one seed, the same for every
design point and scene (common random numbers): derived from the master seed ``design.seed`` with
``numpy.random.SeedSequence([seed, 0x5EED, r])``. With ``replicates.random_road`` the seed drives
the road (``road.seed``, ISO 8608 profile); without it the seed is recorded but changes nothing.

A :class:`Plan` is lazy: ``runs(start, stop)`` expands the runs ``start:stop`` from the design
points they need (:class:`~ti_vehsim.sweep.design.PointStream`), so a sweep of millions of runs
is never held whole. One streaming pass over every run gives the plan's hash (what ``--resume``
compares), the dtype of each factor and derived column (so every chunk's rows have the dtypes of
the whole table) and the values of the parameters that size a run's memory.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pandas as pd

from .base import no_cycle_collection
from .design import PointStream, n_points
from .expr import ExprError
from .spec import Sweep

SEED_SALT = 0x5EED
STANDARD = ("run_id", "point", "replicate", "scene", "seed")
# the scene values that change how much memory a run needs (its trace length, whether it is traced)
SIZE_KEYS = ("dt", "limits.max_time", "trace_hz", "response")
MAX_SIZE_VARIANTS = 4096
SCAN_BLOCK = 8192


def replicate_seed(master: int, replicate: int) -> int:
    """The road / random-number seed of a replicate (0 <= seed < 2**31, fits the kernel's i32)."""
    return int(np.random.SeedSequence([int(master), SEED_SALT, int(replicate)]).generate_state(1, np.uint32)[0] >> 1)


@dataclass
class Runs:
    """The runs ``start:start + len(point)`` of a plan, one entry per run in every list."""
    start: int
    point: list[int]
    replicate: list[int]
    scene: list[int]               # scene index
    seed: list[int]
    values: list[dict]             # factor path -> value (None where the design point has none)
    derived: list[dict]            # derived path -> value (missing after a failed derivation)
    overrides: list[dict]          # what load_scene gets
    problems: dict[int, str]       # run_id -> why the run is invalid before loading

    @property
    def stop(self) -> int:
        return self.start + len(self.point)

    def ids(self) -> range:
        return range(self.start, self.stop)


class _Kind:
    """The dtype a column of values gets (as pandas would infer it over the whole table)."""

    def __init__(self) -> None:
        self.missing = False  # a None or NaN among the values
        self.any = False      # a value that is not missing
        self.all_bool = True
        self.all_num = True   # int or float, not bool
        self.all_int = True

    def add(self, v: Any) -> None:
        if type(v) is float and v == v:  # the common case, first: a number, not an int
            self.any = True
            self.all_bool = self.all_int = False
            return
        if v is None or (isinstance(v, float) and math.isnan(v)):
            self.missing = True
            return
        self.any = True
        b = isinstance(v, bool)
        if not b:
            self.all_bool = False
        if b or not isinstance(v, (int, float)):
            self.all_num = False
        if b or not isinstance(v, int):
            self.all_int = False

    def dtype(self) -> str:
        if self.any and self.all_bool:
            return "boolean" if self.missing else "bool"
        if self.all_num:
            return "int64" if self.any and not self.missing and self.all_int else "float64"
        return "object"


def _series(values: list, dtype: str) -> pd.Series:
    if dtype in ("bool", "boolean", "int64"):
        return pd.Series(values, dtype=dtype)
    if dtype == "float64":
        return pd.Series([np.nan if v is None else float(v) for v in values], dtype="float64")
    return pd.Series(["" if v is None else str(v) for v in values], dtype=object)


@dataclass
class Summary:
    hash: str
    dtypes: dict[str, str]
    n_invalid: int
    size_variants: list[list[dict] | dict]  # per scene: distinct SIZE_KEYS overrides, or their extremes


class Plan:
    """The runs of a sweep (the first ``limit`` of its design), expanded on demand."""

    def __init__(self, sweep: Sweep, limit: int | None = None) -> None:
        spec = sweep.spec
        self.sweep = sweep
        self.R, self.S = spec.replicates.n, len(sweep.bases)
        self.n_points = n_points(sweep)
        self.n_design_runs = self.n_points * self.R * self.S
        self.n_runs = self.n_design_runs if limit is None else max(0, min(int(limit), self.n_design_runs))
        self._points = PointStream(sweep, keep=-(-self.n_runs // (self.R * self.S)))
        self.factor_columns = [f.path for f in sweep.factors]
        self.derived_columns = [p for p, _ in sweep.derived]
        self.seeds = [replicate_seed(spec.design.seed, r) for r in range(self.R)]
        rr = spec.replicates
        self._road_extra: list[dict] = []
        for b in sweep.bases:
            extra: dict[str, Any] = {}
            if rr.random_road and (rr.roughness_class is not None or b.scene.road.profile != "iso8608"):
                extra = {"road.profile": "iso8608", "road.roughness_class": rr.roughness_class or "C"}
            self._road_extra.append(extra)
        self._summary: Summary | None = None
        self._full: Runs | None = None

    # --- run ids ---------------------------------------------------------------------------------
    def scene_of(self, run_id: int) -> int:
        return int(run_id) % self.S

    def scene_count(self, s: int) -> int:
        """Runs of scene ``s`` in the plan."""
        return max(0, -(-(self.n_runs - s) // self.S))

    # --- expansion ---------------------------------------------------------------------------------
    @no_cycle_collection()
    def runs(self, start: int, stop: int) -> Runs:
        """The runs ``start:stop`` (clipped to the plan)."""
        sweep = self.sweep
        start, stop = max(0, int(start)), min(int(stop), self.n_runs)
        stop = max(start, stop)
        R, S = self.R, self.S
        RS = R * S
        p0 = start // RS
        pts = self._points.points(p0, (stop - 1) // RS + 1) if stop > start else []
        random_road = sweep.spec.replicates.random_road
        out = Runs(start, [], [], [], [], [], [], [], {})
        per_point: dict[tuple[int, int], tuple[dict, str | None]] = {}
        for rid in range(start, stop):
            p, rem = divmod(rid, RS)
            r, s = divmod(rem, S)
            values = pts[p - p0]
            got = per_point.get((p, s))
            if got is None:  # derived values and constraints depend on the point and the scene only
                got = per_point[(p, s)] = self._derive(values, s)
            derived, problem = got
            ov = {k: v for k, v in values.items() if v is not None}
            ov.update(derived)
            if random_road:
                ov.update(self._road_extra[s])
                ov["road.seed"] = self.seeds[r]
            if problem is not None:
                out.problems[rid] = problem
            out.point.append(p)
            out.replicate.append(r)
            out.scene.append(s)
            out.seed.append(self.seeds[r])
            out.values.append(values)
            out.derived.append(derived)
            out.overrides.append(ov)
        return out

    def _derive(self, values: dict, s: int) -> tuple[dict, str | None]:
        sweep = self.sweep
        derived: dict[str, Any] = {}

        def look(path):
            if path in values:
                return values[path]
            if path in derived:
                return derived[path]
            return sweep.nominal(s, path)

        for path, e in sweep.derived:
            try:
                v = e(look)
            except ExprError as exc:
                return derived, f"derived {path}: {exc}"
            if isinstance(v, float) and not math.isfinite(v):
                return derived, f"derived {path} = {v} (from '{e.text}') is not finite"
            derived[path] = _typed(v, sweep.nominal(s, path))
        for e, msg in sweep.constraints:
            try:
                ok = e(look)
            except ExprError as exc:
                return derived, f"constraint: {exc}"
            if not ok:
                shown = ", ".join(f"{ref} = {_fmt(look(ref))}" for ref in e.refs)
                return derived, f"{msg} ({shown})" if shown else msg
        return derived, None

    def blocks(self, size: int = SCAN_BLOCK):
        """Every run, ``size`` runs at a time, in run_id order."""
        for a in range(0, self.n_runs, size):
            yield self.runs(a, a + size)

    # --- the pass over every run ---------------------------------------------------------------------
    @property
    def summary(self) -> Summary:
        if self._summary is None:
            self._summary = self._scan()
        return self._summary

    @property
    def hash(self) -> str:
        return self.summary.hash

    @no_cycle_collection()
    def _scan(self) -> Summary:
        h = hashlib.sha256()
        kinds = {c: _Kind() for c in self.factor_columns + self.derived_columns}
        n_invalid = 0
        variants: list[Any] = [set() for _ in range(self.S)]
        encode = json.JSONEncoder(default=repr).encode  # json.dumps(..., default=repr), made once
        for runs in self.blocks():
            for k, rid in enumerate(runs.ids()):
                ov = runs.overrides[k]
                problem = runs.problems.get(rid)
                h.update(encode([rid, runs.scene[k], runs.seed[k], sorted(ov.items()), problem or ""]).encode())
                n_invalid += problem is not None
                for c in self.factor_columns:
                    kinds[c].add(runs.values[k].get(c))
                for c in self.derived_columns:
                    kinds[c].add(runs.derived[k].get(c))
                s = runs.scene[k]
                v = variants[s]
                key = tuple((key, ov[key]) for key in SIZE_KEYS if key in ov)
                if isinstance(v, set):
                    try:
                        v.add(key)
                    except TypeError:  # an unhashable value: keep the extremes only
                        v = variants[s] = _extremes(v)
                    if isinstance(v, set) and len(v) > MAX_SIZE_VARIANTS:
                        v = variants[s] = _extremes(v)
                if isinstance(v, dict):
                    _widen(v, dict(key))
        sizes = [[dict(t) for t in v] if isinstance(v, set) else v for v in variants]
        return Summary(h.hexdigest(), {c: k.dtype() for c, k in kinds.items()}, n_invalid, sizes)

    # --- rows ------------------------------------------------------------------------------------------
    def frame(self, runs: Runs, ids: Sequence[int] | None = None) -> pd.DataFrame:
        """The table rows (STANDARD + factor + derived columns) of ``ids`` (default: all of ``runs``),
        with the dtypes of the whole table."""
        ks = list(range(len(runs.point))) if ids is None else [int(i) - runs.start for i in ids]
        names = self.sweep.scene_names
        at = np.asarray(ks, dtype=np.int64)

        def column(values: list) -> np.ndarray:
            return np.asarray(values, dtype=np.int64)[at] if len(at) else np.zeros(0, dtype=np.int64)

        std = pd.DataFrame({"run_id": runs.start + at, "point": column(runs.point),
                            "replicate": column(runs.replicate),
                            "scene": pd.Series([names[runs.scene[k]] for k in ks], dtype=object),
                            "seed": column(runs.seed)}, columns=list(STANDARD))
        dtypes = self.summary.dtypes
        cols = {c: _series([runs.values[k].get(c) for k in ks], dtypes[c]) for c in self.factor_columns}
        cols.update({c: _series([runs.derived[k].get(c) for k in ks], dtypes[c]) for c in self.derived_columns})
        if not cols:
            return std
        return pd.concat([std, pd.DataFrame(cols, index=std.index)], axis=1)

    # --- the whole plan at once (small plans, tests, the Python API) ----------------------------------
    def _all(self) -> Runs:
        if self._full is None:
            self._full = self.runs(0, self.n_runs)
        return self._full

    @property
    def table(self) -> pd.DataFrame:
        return self.frame(self._all())

    @property
    def overrides(self) -> list[dict]:
        return self._all().overrides

    @property
    def invalid(self) -> dict[int, str]:
        return self._all().problems

    @property
    def scene_index(self) -> np.ndarray:
        return np.asarray(self._all().scene, dtype=np.int64)


def expand(sweep: Sweep, limit: int | None = None) -> Plan:
    return Plan(sweep, limit)


def _extremes(variants) -> dict:
    out: dict = {}
    for key in variants:
        _widen(out, dict(key))
    return out


def _widen(ext: dict, values: dict) -> None:
    """Keep, per size key, the value that needs the most memory: the smallest dt, the longest
    max_time, the highest trace rate, and any response (a traced run)."""
    for key, v in values.items():
        if key == "response":
            if v is not None:
                ext[key] = v
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            continue
        old = ext.get(key)
        if old is None or (v < old if key == "dt" else v > old):
            ext[key] = v


def _typed(value: Any, nominal: Any) -> Any:
    if isinstance(value, float) and isinstance(nominal, int) and not isinstance(nominal, bool) \
            and math.isfinite(value) and value.is_integer():
        return int(value)
    return value


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return repr(v) if isinstance(v, str) else str(v)
