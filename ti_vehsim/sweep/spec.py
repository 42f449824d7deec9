"""The sweep YAML: schema (pydantic), loading with file/line/key errors, and resolved factors.

A sweep file names one or more scenes (paths relative to the sweep file), the factors (dotted
parameter paths with ``levels``, a ``range`` or a ``distribution``), derived parameters and
constraints (safe expressions, :mod:`ti_vehsim.sweep.expr`), the design, replicates and metrics::

    name: driver_mass
    scenes: [../scenes/thesis_accel_100m.yaml]
    factors:
      - {path: vehicle.mass.driver, range: [0, 120], step: 10}
    design: {method: full_factorial}
    metrics: [event_time, top_speed]
"""

from __future__ import annotations

import difflib
import hashlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..config.inputs import FileProblem, describe, shown_key, shown_path
from ..config.load import (
    ConfigError,
    LoadedScene,
    display_path,
    load_scene,
    parse_path,
    read_yaml,
    set_path,
    validate,
)
from ..config.schema import ALL_METRICS, SceneSpec, VehicleSpec
from ..scoring import ScoringSpec
from .base import MAX_ITEMS, MAX_LEVELS, MAX_RUNS, MAX_VALUES, SweepError, error_at, location
from .design import check_design
from .expr import Expr, ExprError

__all__ = ["SweepError", "Sweep", "Factor", "SweepSpec", "load_sweep_file", "file_hash", "scene_input_files",
           "nominal_value", "check_path", "DEFAULT_CHUNK", "MAX_RUNS", "MAX_VALUES", "MAX_LEVELS", "MAX_ITEMS"]

METHODS = ("full_factorial", "one_at_a_time", "lhs", "sobol", "halton", "saltelli", "monte_carlo")
DEFAULT_CHUNK = 4096

class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Scalar = Union[bool, int, float, Annotated[str, Field(max_length=1000)]]
Path_ = Annotated[str, Field(max_length=200)]


# --------------------------------------------------------------------------------------------
# distributions
# --------------------------------------------------------------------------------------------
class NormalDist(_M):
    mean: Optional[Finite] = Field(None, description="default: the scene's nominal value")
    sd: Positive


class _Interval(_M):
    """A distribution on lo < hi (``kind`` names it in the error)."""
    kind: ClassVar[str]
    lo: Finite
    hi: Finite

    @model_validator(mode="after")
    def _check_interval(self):
        if not self.lo < self.hi:
            raise ValueError(f"{self.kind} needs lo < hi (got lo = {self.lo}, hi = {self.hi})")
        return self


class UniformDist(_Interval):
    kind: ClassVar[str] = "uniform"


class TruncNormDist(_Interval):
    kind: ClassVar[str] = "truncnorm"
    mean: Optional[Finite] = Field(None, description="default: the scene's nominal value")
    sd: Positive


class TriangularDist(_Interval):
    kind: ClassVar[str] = "triangular"
    mode: Optional[Finite] = Field(None, description="default: the scene's nominal value")

    @model_validator(mode="after")
    def _check_mode(self):
        if self.mode is not None and not self.lo <= self.mode <= self.hi:
            raise ValueError(f"triangular needs lo <= mode <= hi (got {self.lo}, {self.mode}, {self.hi})")
        return self


class ChoiceDist(_M):
    values: list[Scalar] = Field(min_length=1, max_length=100_000)
    p: Optional[list[Annotated[float, Field(ge=0, allow_inf_nan=False)]]] = Field(
        None, description="probabilities of the values (default: equal)")

    @model_validator(mode="after")
    def _check(self):
        if self.p is not None:
            if len(self.p) != len(self.values):
                raise ValueError(f"choice: p has {len(self.p)} entries for {len(self.values)} values")
            if abs(sum(self.p) - 1.0) > 1e-9:
                raise ValueError(f"choice: p must add up to 1 (adds up to {sum(self.p):g})")
        return self


class DistributionSpec(_M):
    normal: Optional[NormalDist] = None
    uniform: Optional[UniformDist] = None
    truncnorm: Optional[TruncNormDist] = None
    triangular: Optional[TriangularDist] = None
    choice: Optional[ChoiceDist] = None

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("normal", "uniform", "truncnorm", "triangular", "choice") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of normal, uniform, truncnorm, triangular or choice"
                             + (f" (got {', '.join(given)})" if given else ""))
        return self

    @property
    def kind(self) -> str:
        return next(k for k in ("normal", "uniform", "truncnorm", "triangular", "choice") if getattr(self, k) is not None)


# --------------------------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------------------------
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class FactorSpec(_M):
    path: Path_ = Field(description="dotted parameter path, e.g. vehicle.mass.driver")
    name: Optional[Annotated[str, Field(max_length=64)]] = Field(
        None, description="short name for expressions (default: the last key)")
    levels: Optional[list[Scalar]] = Field(None, min_length=1, max_length=100_000)
    range: Optional[list[Finite]] = Field(None, min_length=2, max_length=2, description="[lo, hi]")
    step: Optional[Positive] = Field(None, description="with range: levels lo, lo + step, ... hi")
    distribution: Optional[DistributionSpec] = None

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("levels", "range", "distribution") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of levels, range or distribution"
                             + (f" (got {', '.join(given)})" if given else ""))
        if self.step is not None and self.range is None:
            raise ValueError("step goes with range")
        if self.range is not None and not self.range[0] < self.range[1]:
            raise ValueError(f"range needs lo < hi (got {self.range})")
        if self.range is not None and self.step is not None:
            if (self.range[1] - self.range[0]) / self.step > 100_000:
                raise ValueError("range / step gives more than 100000 levels")
        if self.levels is not None:
            seen: set = set()
            for v in self.levels:
                if (type(v), v) in seen:
                    raise ValueError(f"level {describe(v)} is listed twice")
                seen.add((type(v), v))
        if self.name is not None and not _NAME.match(self.name):
            raise ValueError(f"name '{shown_key(self.name)}' must be an identifier (letters, digits, _)")
        return self


Expression = Annotated[str, Field(max_length=1000)]


class DerivedSpec(_M):
    path: Path_ = Field(description="dotted parameter path the value is written to")
    expr: Expression = Field(description="expression over factor names / parameter paths")


class ConstraintSpec(_M):
    expr: Expression = Field(description="a run is invalid unless this is true")
    message: Optional[Annotated[str, Field(max_length=200)]] = None


class DesignSpec(_M):
    method: Literal["full_factorial", "one_at_a_time", "lhs", "sobol", "halton", "saltelli", "monte_carlo"]
    n: Optional[Annotated[int, Field(ge=1, lt=2**63)]] = Field(
        None, description="design points (full_factorial / one_at_a_time: computed; if given, must match)")
    seed: Annotated[int, Field(ge=0, lt=2**63)] = Field(0, description="master seed of the sweep")
    scramble: bool = Field(True, description="randomised QMC (lhs: random position in each stratum)")
    calc_second_order: Optional[bool] = Field(None, description="saltelli: add the cross-sample block (default true)")
    n_levels: Annotated[int, Field(ge=2, le=1000)] = Field(
        5, description="one_at_a_time: levels per range/distribution factor")

    @model_validator(mode="after")
    def _check(self):
        if self.calc_second_order is not None and self.method != "saltelli":
            raise ValueError("calc_second_order is for method: saltelli")
        return self


class ReplicatesSpec(_M):
    n: Annotated[int, Field(ge=1, le=100_000)] = 1
    random_road: bool = Field(False, description="each replicate drives its own ISO 8608 road (road.seed)")
    roughness_class: Optional[Literal["A", "B", "C", "D", "E", "F", "G", "H"]] = Field(
        None, description="with random_road: ISO 8608 class (default: the scene's, or C on a flat scene)")


class DaskSpec(_M):
    scheduler: str = Field(description="tcp://host:port, or 'local' / 'local:N' for a LocalCluster")


class SweepSpec(_M):
    name: Annotated[str, Field(max_length=100)]
    description: Annotated[str, Field(max_length=10_000)] = ""
    scenes: list[Annotated[str, Field(max_length=4096)]] = Field(
        min_length=1, max_length=MAX_ITEMS, description="scene YAML files, relative to this sweep file")
    factors: list[FactorSpec] = Field(default_factory=list, max_length=MAX_ITEMS)
    derived: list[DerivedSpec] = Field(default_factory=list, max_length=MAX_ITEMS)
    constraints: list[Union[Expression, ConstraintSpec]] = Field(default_factory=list, max_length=MAX_ITEMS)
    design: DesignSpec = DesignSpec(method="full_factorial")
    replicates: ReplicatesSpec = ReplicatesSpec()
    metrics: Optional[list[Annotated[str, Field(max_length=100)]]] = Field(
        None, min_length=1, max_length=200, description="default: every scene's metrics")
    chunk: Optional[Annotated[int, Field(ge=1, le=1 << 20)]] = Field(None, description="vehicles per kernel launch")
    arch: Optional[Literal["cpu", "cuda", "vulkan", "gpu"]] = None
    fp: Optional[Literal["f32", "f64"]] = None
    dask: Optional[DaskSpec] = None
    scoring: Optional[ScoringSpec] = Field(None, description="competition points of the design points "
                                                             "(ti_vehsim.scoring): rules, year, references")


# --------------------------------------------------------------------------------------------
# resolved sweep
# --------------------------------------------------------------------------------------------
@dataclass
class Factor:
    path: str
    name: str | None
    spec: FactorSpec
    levels: list | None          # discrete levels (levels, range+step, choice); None if continuous
    bounds: tuple[float, float] | None
    nominal: Any                 # value in the first scene
    dist: Any = None             # frozen scipy distribution (continuous distribution factors)

    @property
    def kind(self) -> str:
        return "discrete" if self.levels is not None else "continuous"

    def info(self) -> dict:
        out: dict[str, Any] = {"path": self.path, "kind": self.kind}
        if self.name:
            out["name"] = self.name
        if self.levels is not None:
            out["levels"] = list(self.levels)
        if self.bounds is not None:
            out["bounds"] = [float(self.bounds[0]), float(self.bounds[1])]
        if self.spec.distribution is not None:
            d = self.spec.distribution
            out["distribution"] = {d.kind: getattr(d, d.kind).model_dump()}
            if d.kind in ("normal", "truncnorm") and getattr(d, d.kind).mean is None:
                out["distribution"][d.kind]["mean"] = self.nominal
            if d.kind == "triangular" and d.triangular.mode is None:
                out["distribution"][d.kind]["mode"] = self.nominal
        return out

    def from_unit(self, u):
        """Map unit-cube coordinates (array) to factor values (list of Python scalars)."""
        import numpy as np

        u = np.asarray(u, dtype=float)
        if self.levels is not None:
            if self.spec.distribution is not None and self.spec.distribution.choice is not None \
                    and self.spec.distribution.choice.p is not None:
                cum = np.cumsum(self.spec.distribution.choice.p)
                cum[-1] = 1.0
                idx = np.searchsorted(cum, u, side="right")
            else:
                idx = np.floor(u * len(self.levels)).astype(int)
            idx = np.clip(idx, 0, len(self.levels) - 1)
            return [self.levels[i] for i in idx]
        if self.dist is not None:
            uu = np.clip(u, 1e-12, 1.0 - 1e-12)
            with np.errstate(all="ignore"):  # an extreme distribution's value is the schema's to refuse, per run
                return [float(x) for x in self.dist.ppf(uu)]
        lo, hi = self.bounds
        return [float(x) for x in lo + u * (hi - lo)]

    def oat_levels(self, n: int) -> list:
        import numpy as np

        if self.levels is not None:
            return list(self.levels)
        if self.dist is not None:
            return self.from_unit((np.arange(n) + 0.5) / n)
        lo, hi = self.bounds
        return [float(x) for x in np.linspace(lo, hi, n)]


@dataclass
class Sweep:
    spec: SweepSpec
    file: Path
    raw: dict
    lines: dict
    hash: str
    input_hashes: dict[str, str]  # every file the runs are loaded from, keyed relative to the sweep file
    input_paths: dict[str, Path]  # the same keys -> the files
    scene_files: list[Path]
    bases: list[LoadedScene]
    factors: list[Factor]
    derived: list[tuple[str, Expr]]
    constraints: list[tuple[Expr, str]]
    metrics: list[str]
    aliases: dict[str, str] = field(default_factory=dict)
    _nominal_cache: dict = field(default_factory=dict)

    @property
    def scene_names(self) -> list[str]:
        return [b.scene.name for b in self.bases]

    def nominal(self, scene_index: int, path: str) -> Any:
        key = (scene_index, path)
        if key not in self._nominal_cache:
            self._nominal_cache[key] = nominal_value(self.bases[scene_index], parse_path(path))
        return self._nominal_cache[key]

    def step_notes(self) -> list[str]:
        """Warnings for a design difference the scenes' time step does not resolve: a tyre lag's cost on
        a track with corners is a third of its value at 5 ms for 0.1 m, within 2 % at 1 ms (MODEL.md,
        "Tyre relaxation length"), and a sweep of the relaxation length is asking for that cost."""
        lag = [f for f in self.factors if f.path == LAG_PATH and (f.levels is None or len(f.levels) > 1)]
        if not lag:
            return []
        if any(d.path == "dt" for d in self.spec.derived):
            return []
        dt = next((f for f in self.factors if f.path == "dt"), None)
        given = None  # the largest dt the sweep's own dt factor asks for
        if dt is not None:
            numbers = [float(v) for v in (dt.levels or []) if isinstance(v, (int, float)) and not isinstance(v, bool)]
            given = max(numbers) if numbers else dt.bounds[1] if dt.bounds is not None else None
            if given is None:  # a distribution of steps: not judged here
                return []
        notes = []
        for base in self.bases:
            track = base.scene.track
            if track is None or not (track.geometry().curvature != 0.0).any():
                continue
            worst = base.scene.dt if given is None else given
            if worst <= LAG_DT:
                continue
            notes.append(f"factor '{lag[0].name or lag[0].path}' varies {LAG_PATH} on {base.scene.name} at dt = "
                         f"{worst * 1e3:g} ms, where a tyre lag's cost is under-resolved (0.1 m at 5 ms: a third "
                         f"of it); add the factor {{path: dt, levels: [{LAG_DT:g}]}} (MODEL.md, 'Tyre relaxation "
                         "length')")
        return notes


LAG_PATH = "vehicle.tyre.relaxation_length"
LAG_DT = 0.001  # s: the step at which a tyre lag's cost on the autocross is within 2 % of a fine step's


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_input_files(scene_file: Path, overrides: dict | None = None) -> list[Path]:
    """Every file that loading this scene (with these overrides) reads: the scene, its vehicle, its
    track file and the track's CSV centreline (relative to the file that names it)."""
    data, _ = read_yaml(scene_file)
    ov = overrides or {}
    out = [scene_file]
    veh = ov.get("vehicle", data.get("vehicle"))
    if isinstance(veh, str):
        out.append(display_path(scene_file.parent / veh))
    track = ov.get("track", data.get("track"))
    csv, base = None, scene_file.parent
    if isinstance(track, str):
        tp = display_path(scene_file.parent / track)
        out.append(tp)
        if tp.is_file():
            tdata, _ = read_yaml(tp)
            csv, base = tdata.get("csv"), tp.parent
    elif isinstance(track, dict):
        csv = ov.get("track.csv", track.get("csv"))
    if isinstance(csv, str):
        out.append(Path(csv) if Path(csv).is_absolute() else display_path(base / csv))
    return [p for p in dict.fromkeys(out) if p.is_file()]


def nominal_value(loaded: LoadedScene, parts: tuple) -> Any:
    """The value at ``parts`` in a validated scene/vehicle (defaults included); KeyError if none."""
    node: Any = loaded.vehicle if parts[0] == "vehicle" else loaded.scene
    rest = parts[1:] if parts[0] == "vehicle" else parts
    for part in rest:
        if isinstance(part, int):
            node = node[part]
        elif isinstance(node, BaseModel):
            if part not in type(node).model_fields:
                raise KeyError(part)
            node = getattr(node, part)
        elif isinstance(node, dict):
            node = node[part]
        else:
            raise KeyError(part)
    if isinstance(node, BaseModel):
        return node.model_dump()
    return node


def check_path(loaded: LoadedScene, path: str) -> tuple:
    """Parse and check a parameter path against the scene/vehicle schema (did-you-mean on typos)."""
    parts = parse_path(path)
    if parts[0] == "vehicle" and len(parts) > 1:
        data, _ = read_yaml(loaded.vehicle_file)
        try:
            set_path(data, VehicleSpec, parts[1:], 0.0, path[len("vehicle."):])
        except ConfigError as exc:
            text = str(exc).replace("override '", "override 'vehicle.", 1)
            text = text.replace("did you mean '", "did you mean 'vehicle.")
            raise ConfigError(text) from None
    else:
        data, _ = read_yaml(loaded.scene_file)
        set_path(data, SceneSpec, parts, 0.0, path)
    return parts


def _make_dist(d: DistributionSpec, nominal: Any, where: str):
    import numpy as np
    from scipy import stats

    k = d.kind
    spec = getattr(d, k)

    def centre(v):
        if v is not None:
            return v
        if isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
            raise SweepError(f"{where}: {k} needs a value for "
                             f"{'mode' if k == 'triangular' else 'mean'} (the nominal value is {describe(nominal)})")
        return float(nominal)

    if k == "normal":
        dist = stats.norm(loc=centre(spec.mean), scale=spec.sd)
        with np.errstate(all="ignore"):
            return dist, (float(dist.ppf(0.001)), float(dist.ppf(0.999)))
    if k == "uniform":
        return stats.uniform(loc=spec.lo, scale=spec.hi - spec.lo), (spec.lo, spec.hi)
    if k == "truncnorm":
        m = centre(spec.mean)
        a, b = (spec.lo - m) / spec.sd, (spec.hi - m) / spec.sd
        return stats.truncnorm(a, b, loc=m, scale=spec.sd), (spec.lo, spec.hi)
    if k == "triangular":
        mode = centre(spec.mode)
        if not spec.lo <= mode <= spec.hi:
            raise SweepError(f"{where}: triangular mode {mode} (nominal) is outside [{spec.lo}, {spec.hi}]")
        c = (mode - spec.lo) / (spec.hi - spec.lo)
        return stats.triang(c, loc=spec.lo, scale=spec.hi - spec.lo), (spec.lo, spec.hi)
    raise AssertionError(k)


def _range_levels(lo: float, hi: float, step: float) -> list[float]:
    n = int(math.floor((hi - lo) / step + 1e-9))
    out = [round(lo + i * step, 12) for i in range(n + 1)]
    return [float(v) for v in out]


def load_sweep_file(path: str | Path) -> Sweep:
    """Read, validate and resolve a sweep YAML; every problem is a :class:`ConfigError` naming the
    file, the line and the key."""
    file = display_path(Path(path))
    raw, lines = read_yaml(file)
    spec: SweepSpec = validate(SweepSpec, raw, file, lines)  # type: ignore[assignment]

    # scenes
    scene_files, bases = [], []
    sweep_hash = file_hash(file)
    inputs: dict[str, Path] = {}  # scene / vehicle / track / track CSV files, keyed relative to the sweep file

    def rel(p: Path) -> str:
        return os.path.relpath(Path(p).resolve(), file.resolve().parent)

    for i, s in enumerate(spec.scenes):
        sp = display_path(file.parent / s)
        try:
            base = load_scene(sp)
        except FileProblem as exc:
            raise error_at(file, lines, ("scenes", i), f"scene file '{shown_path(s)}' {exc.problem} "
                                                   f"(looked for {shown_path(sp)})") from None
        except ConfigError as exc:
            where = f"{location(file, lines, ('scenes', i))}: scenes[{i}]"
            raise SweepError("\n".join(f"{where}: {line}" for line in str(exc).splitlines())) from None
        scene_files.append(sp)
        bases.append(base)
        for p in scene_input_files(sp):
            inputs.setdefault(rel(p), p)
        for f in spec.factors:  # a factor whose levels name other vehicle or track files
            if f.path in ("vehicle", "track") and f.levels is not None:
                for v in f.levels:
                    if isinstance(v, str):
                        for p in scene_input_files(sp, {f.path: v}):
                            inputs.setdefault(rel(p), p)
    names = [b.scene.name for b in bases]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise error_at(file, lines, ("scenes",), f"two scenes have the same name '{dup[0]}' (results are keyed by scene name)")

    # factors
    factors: list[Factor] = []
    aliases: dict[str, str] = {}
    seen_paths: dict[str, int] = {}
    for i, f in enumerate(spec.factors):
        loc = ("factors", i, "path")
        for b in bases:
            try:
                parts = check_path(b, f.path)
            except ConfigError as exc:
                raise error_at(file, lines, loc, str(exc)) from None
        if f.path in seen_paths:
            raise error_at(file, lines, loc, f"'{shown_key(f.path)}' is already factors[{seen_paths[f.path]}]")
        seen_paths[f.path] = i
        try:
            nominal = nominal_value(bases[0], parts)
        except (KeyError, IndexError, TypeError):
            nominal = None
        where = location(file, lines, ("factors", i))
        levels, bounds, dist = None, None, None
        if f.levels is not None:
            levels = list(f.levels)
        elif f.range is not None:
            if f.step is not None:
                levels = _range_levels(f.range[0], f.range[1], f.step)
            else:
                bounds = (float(f.range[0]), float(f.range[1]))
        else:
            d = f.distribution
            if d.choice is not None:
                levels = list(d.choice.values)
            else:
                dist, bounds = _make_dist(d, nominal, f"{where}: factors[{i}].distribution")
        factors.append(Factor(f.path, f.name, f, levels, bounds, nominal, dist))
        if f.name:
            if f.name in aliases:
                raise error_at(file, lines, ("factors", i, "name"), f"name '{f.name}' is used twice")
            aliases[f.name] = f.path
    # default aliases: the last key of each path, where unique and not an explicit name
    lasts: dict[str, list[str]] = {}
    for fac in factors:
        last = re.sub(r"\[(\d+)\]", r"_\1", fac.path.split(".")[-1])
        lasts.setdefault(last, []).append(fac.path)
    for last, paths in lasts.items():
        if len(paths) == 1 and last not in aliases:
            aliases[last] = paths[0]

    # derived parameters
    derived: list[tuple[str, Expr]] = []
    for i, d in enumerate(spec.derived):
        loc = ("derived", i)
        for b in bases:
            try:
                check_path(b, d.path)
            except ConfigError as exc:
                raise error_at(file, lines, loc + ("path",), str(exc)) from None
        if d.path in seen_paths:
            raise error_at(file, lines, loc + ("path",),
                       f"'{shown_key(d.path)}' is a factor; a derived parameter needs its own path")
        try:
            e = Expr(d.expr, aliases)
        except ExprError as exc:
            raise error_at(file, lines, loc + ("expr",), str(exc)) from None
        _check_refs(e, bases, file, lines, loc + ("expr",), aliases)
        seen_paths[d.path] = -1
        derived.append((d.path, e))

    constraints: list[tuple[Expr, str]] = []
    for i, c in enumerate(spec.constraints):
        text, msg = (c, None) if isinstance(c, str) else (c.expr, c.message)
        loc = ("constraints", i) if isinstance(c, str) else ("constraints", i, "expr")
        try:
            e = Expr(text, aliases)
        except ExprError as exc:
            raise error_at(file, lines, loc, str(exc)) from None
        _check_refs(e, bases, file, lines, loc, aliases)
        constraints.append((e, msg or f"constraint '{text if len(text) <= 60 else text[:57] + '...'}' is not met"))

    # metrics
    if spec.metrics is not None:
        metrics = list(spec.metrics)
        for i, m in enumerate(metrics):
            if m not in ALL_METRICS:
                close = difflib.get_close_matches(m, ALL_METRICS, n=1) if len(m) <= 64 else []
                hint = f" (did you mean '{close[0]}'?)" if close else " (see the metrics table in the README)"
                raise error_at(file, lines, ("metrics", i), f"unknown metric '{shown_key(m)}'{hint}")
        if len(set(metrics)) != len(metrics):
            raise error_at(file, lines, ("metrics",), "a metric is listed twice")
    else:
        metrics = []
        for b in bases:
            for m in b.scene.metrics:
                if m not in metrics:
                    metrics.append(m)

    # competition scoring: its scenes, events and metrics must be this sweep's
    if spec.scoring is not None:
        from ..scoring import ScoringError, resolve  # noqa: PLC0415

        try:
            resolve(spec.scoring, [b.scene.name for b in bases], metrics)
        except ScoringError as exc:
            raise error_at(file, lines, ("scoring",) + exc.loc, str(exc)) from None

    rep = spec.replicates
    if rep.random_road and "road.seed" in seen_paths:
        raise error_at(file, lines, ("replicates", "random_road"),
                   "road.seed is a factor or derived parameter; random_road would overwrite it")
    if rep.roughness_class is not None and not rep.random_road:
        raise error_at(file, lines, ("replicates", "roughness_class"), "roughness_class goes with random_road: true")

    hashes = {k: file_hash(p) for k, p in inputs.items()}
    sweep = Sweep(spec, file, raw, lines, sweep_hash, hashes, inputs, scene_files, bases, factors, derived,
                  constraints, metrics, aliases)
    check_design(sweep)
    return sweep


def _check_refs(e: Expr, bases, file, lines, loc, aliases) -> None:
    for ref in e.refs:
        for b in bases:
            try:
                parts = check_path(b, ref)
            except ConfigError as exc:
                names = ", ".join(sorted(aliases)[:10]) + (", ..." if len(aliases) > 10 else "") or "none"
                raise error_at(file, lines, loc, f"'{shown_key(ref)}' is neither a factor name ({names}) nor a "
                                             f"parameter path: {exc}") from None
            try:
                nominal_value(b, parts)
            except (KeyError, IndexError, TypeError):
                raise error_at(file, lines, loc, f"'{shown_key(ref)}' has no value in scene '{b.scene.name}'") from None
