"""Expansion of a sweep into runs: design point x replicate x scene, with derived parameters,
constraints, seeds and the override set each run is loaded with.

``run_id`` = (point x replicates + replicate) x scenes + scene index, so the first N runs (``--limit``)
cover the first design points on every scene. Each replicate r has one seed, the same for every
design point and scene (common random numbers): derived from the master seed ``design.seed`` with
``numpy.random.SeedSequence([seed, 0x5EED, r])``. With ``replicates.random_road`` the seed drives
the road (``road.seed``, ISO 8608 profile); without it the seed is recorded but changes nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from .design import design_points
from .expr import ExprError
from .spec import Sweep

SEED_SALT = 0x5EED
STANDARD = ("run_id", "point", "replicate", "scene", "seed")


def replicate_seed(master: int, replicate: int) -> int:
    """The road / random-number seed of a replicate (0 <= seed < 2**31, fits the kernel's i32)."""
    return int(np.random.SeedSequence([int(master), SEED_SALT, int(replicate)]).generate_state(1, np.uint32)[0] >> 1)


@dataclass
class Plan:
    table: pd.DataFrame            # STANDARD + factor + derived columns, one row per run, run_id == row
    scene_index: np.ndarray        # per run
    overrides: list[dict]          # per run: what load_scene gets
    invalid: dict[int, str]        # runs known invalid before loading (derived / constraint failures)
    n_design_runs: int             # runs of the whole design (before --limit)
    n_points: int
    factor_columns: list[str]
    derived_columns: list[str]
    hash: str

    @property
    def n_runs(self) -> int:
        return len(self.table)


def _column(values: list) -> pd.Series | list:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if vals and all(isinstance(v, bool) for v in vals):
        return pd.Series(values, dtype="boolean") if len(vals) != len(values) else pd.Series(values, dtype=bool)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        if vals and len(vals) == len(values) and all(isinstance(v, int) for v in vals):
            return pd.Series(values, dtype="int64")
        return pd.Series([np.nan if v is None else float(v) for v in values], dtype="float64")
    return pd.Series(["" if v is None else str(v) for v in values], dtype=object)


def _typed(value: Any, nominal: Any) -> Any:
    if isinstance(value, float) and isinstance(nominal, int) and not isinstance(nominal, bool) \
            and math.isfinite(value) and value.is_integer():
        return int(value)
    return value


def expand(sweep: Sweep, limit: int | None = None) -> Plan:
    spec = sweep.spec
    points = design_points(sweep)
    R, S = spec.replicates.n, len(sweep.bases)
    total = len(points) * R * S
    n = total if limit is None else max(0, min(int(limit), total))
    seeds = [replicate_seed(spec.design.seed, r) for r in range(R)]
    fpaths = [f.path for f in sweep.factors]
    dpaths = [p for p, _ in sweep.derived]
    rows_std: list[tuple] = []
    fvals: dict[str, list] = {p: [] for p in fpaths}
    dvals: dict[str, list] = {p: [] for p in dpaths}
    scene_index = np.zeros(n, dtype=np.int64)
    overrides: list[dict] = []
    invalid: dict[int, str] = {}
    rr = spec.replicates
    road_extra: list[dict] = []
    for b in sweep.bases:
        extra: dict[str, Any] = {}
        if rr.random_road and (rr.roughness_class is not None or b.scene.road.profile != "iso8608"):
            extra = {"road.profile": "iso8608", "road.roughness_class": rr.roughness_class or "C"}
        road_extra.append(extra)

    run_id = 0
    for p, pt in enumerate(points):
        if run_id >= n:
            break
        for r in range(R):
            if run_id >= n:
                break
            for s in range(S):
                if run_id >= n:
                    break
                values = dict(pt)
                derived: dict[str, Any] = {}
                problem = None

                def look(path, _v=values, _d=derived, _s=s):
                    if path in _v:
                        return _v[path]
                    if path in _d:
                        return _d[path]
                    return sweep.nominal(_s, path)

                for path, e in sweep.derived:
                    try:
                        v = e(look)
                    except ExprError as exc:
                        problem = f"derived {path}: {exc}"
                        break
                    if isinstance(v, float) and not math.isfinite(v):
                        problem = f"derived {path} = {v} (from '{e.text}') is not finite"
                        break
                    derived[path] = _typed(v, sweep.nominal(s, path))
                if problem is None:
                    for e, msg in sweep.constraints:
                        try:
                            ok = e(look)
                        except ExprError as exc:
                            problem = f"constraint: {exc}"
                            break
                        if not ok:
                            shown = ", ".join(f"{ref} = {_fmt(look(ref))}" for ref in e.refs)
                            problem = f"{msg} ({shown})" if shown else msg
                            break
                ov = {k: v for k, v in values.items() if v is not None}
                ov.update(derived)
                if rr.random_road:
                    ov.update(road_extra[s])
                    ov["road.seed"] = seeds[r]
                if problem is not None:
                    invalid[run_id] = problem
                rows_std.append((run_id, p, r, sweep.bases[s].scene.name, seeds[r]))
                for path in fpaths:
                    fvals[path].append(values.get(path))
                for path in dpaths:
                    dvals[path].append(derived.get(path))
                scene_index[run_id] = s
                overrides.append(ov)
                run_id += 1

    std = pd.DataFrame(rows_std, columns=list(STANDARD))
    std = std.astype({"run_id": "int64", "point": "int64", "replicate": "int64", "seed": "int64"})
    std["scene"] = std["scene"].astype(object)
    cols = {**{p: _column(v) for p, v in fvals.items()}, **{p: _column(v) for p, v in dvals.items()}}
    extra_cols = pd.DataFrame(cols, index=std.index) if cols else None
    table = pd.concat([std, extra_cols], axis=1) if extra_cols is not None else std
    h = hashlib.sha256()
    for i in range(len(table)):
        h.update(json.dumps([i, int(scene_index[i]), rows_std[i][4], sorted(overrides[i].items()),
                             invalid.get(i, "")], default=repr).encode())
    return Plan(table, scene_index, overrides, invalid, total, len(points), fpaths, dpaths, h.hexdigest())


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return repr(v) if isinstance(v, str) else str(v)
