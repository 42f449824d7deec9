"""A chunk's runs made ready for the kernel: validated and converted to parameter arrays a group of
runs at a time, not a scene validated per run.

The runs of a chunk are grouped by everything in their overrides that is not a number the lanes can
take as an array (a vehicle or track file, a name, a list, an indexed key, a key of the sectors or
the road that the batch shares): one *template* per group, the scene loaded and validated with
those overrides (once per sweep, kept for later chunks). The numbers (a driver mass, a CG height)
are checked and applied as columns (:mod:`ti_vehsim.config.lanes`, ``engine.params.lane_matrices``).
A run that fails those checks, or a group the arrays cannot take, is loaded on its own with
``load_scene`` (the message of an invalid run is always that of its full validation), as is a run
of a scene that records traces for its metrics (``response:``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..config.lanes import LaneSet, Opaque, leaf
from ..config.load import ConfigError, LoadedScene, load_scene, parse_path
from .base import no_cycle_collection

# scene keys the runs of one batch must share (``engine.params.shared_key``), except these
_SHARED = ("manoeuvre", "road", "track")
_PER_LANE = {("manoeuvre", "initial_speed"), ("road", "seed"), ("road", "height")}
MAX_TEMPLATES = 1024


def one_line(text: Any) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


@dataclass
class Launch:
    """Runs of one kernel batch: the template they share sectors, road and path with, their packed
    parameters and initial state, the step budget and their positions in the chunk."""
    scene: LoadedScene
    params: np.ndarray
    state: np.ndarray
    max_steps: int
    lanes: list[int]
    described: list[tuple[str, dict]] | None = None  # each lane's scene name and vehicle_geometry, where asked


@dataclass
class Prepared:
    """A chunk's valid runs as launches, and the runs loaded one by one (``loaded``, at
    ``loaded_lanes``); ``invalid``: position -> message."""
    launches: list[Launch] = field(default_factory=list)
    loaded: list[LoadedScene] = field(default_factory=list)
    loaded_lanes: list[int] = field(default_factory=list)
    invalid: dict[int, str] = field(default_factory=dict)

    @property
    def order(self) -> list[int]:
        """Positions of the valid runs in the order the results come back."""
        return [k for la in self.launches for k in la.lanes] + self.loaded_lanes

    @property
    def n(self) -> int:
        return sum(len(la.lanes) for la in self.launches) + len(self.loaded)

    def scenes(self) -> list[LoadedScene]:
        """One scene per valid run, for the memory estimate (a template stands for its lanes)."""
        return [la.scene for la in self.launches for _ in la.lanes] + self.loaded


def _array_path(path: str) -> bool:
    """Whether a number at ``path`` can differ between the lanes of one batch."""
    parts = parse_path(path)
    if any(isinstance(p, int) for p in parts):  # an entry of a list: the list is the template's
        return False
    if parts[0] == "vehicle":
        return True
    return parts[0] not in _SHARED or tuple(parts[:2]) in _PER_LANE and len(parts) == 2


def _frozen(v: Any) -> tuple:
    return (type(v).__name__, repr(v))


class Preparer:
    """Prepares the chunks of one sweep; keeps the templates (and their refusals) between chunks."""

    def __init__(self, scene_files: Sequence[Path | Any], vehicle: Any = None, geometry: bool = False) -> None:
        """``scene_files``: scene files (or mappings); ``vehicle``: a vehicle file or mapping instead of
        theirs (``load_scene``'s); ``geometry``: give each launch its lanes' scene names and
        ``vehicle_geometry`` (``Launch.described``)."""
        self.files = list(scene_files)
        self.vehicle = vehicle
        self.geometry = geometry
        self._templates: dict[tuple, Any] = {}
        self._paths: dict[str, bool] = {}
        self._every: dict[tuple, bool] = {}  # override keys -> every one is an array path

    def _takes_array(self, path: str) -> bool:
        """Whether the override ``path`` can be a number in an array over the lanes (memoised)."""
        ok = self._paths.get(path)
        if ok is None:
            try:
                ok = _array_path(path)
            except ConfigError:  # a key that is not a path: its run's loading says so
                ok = False
            self._paths[path] = ok
        return ok

    def _split(self, s: int, ov: dict) -> tuple[tuple, dict, list]:
        """(group key, the overrides the template takes, the numbers the lanes take) of one run."""
        names = tuple(ov)
        values = list(ov.values())
        every = self._every.get(names)
        if every is None:
            if len(self._every) >= MAX_TEMPLATES:
                self._every.clear()
            every = self._every[names] = all(self._takes_array(p) for p in names)
        if every and all(type(v) in (int, float) for v in values):  # the usual run: numbers only
            return (s, (), names), {}, values
        other: dict = {}
        names_, values_ = [], []
        for path, v in ov.items():
            if self._takes_array(path) and type(v) in (int, float):
                names_.append(path)
                values_.append(v)
            else:
                other[path] = v
        key = (s, tuple((p, _frozen(v)) for p, v in other.items()), tuple(names_))
        return key, other, values_

    def _template(self, key: tuple, other: dict):
        """(template, leaves) of a group, or None where its runs are loaded one by one."""
        if key in self._templates:
            return self._templates[key]
        s, _, names = key
        got = None
        try:
            t = load_scene(self.files[s], other, self.vehicle)
        except ConfigError:
            t = None
        if t is not None and t.scene.response is None:
            leaves = [leaf(t, p) for p in names]
            if all(lf is not None for lf in leaves):
                got = (t, leaves)
        if len(self._templates) >= MAX_TEMPLATES:
            self._templates.clear()
        self._templates[key] = got
        return got

    @no_cycle_collection()
    def prepare(self, runs: Sequence[tuple[int, int, dict]]) -> Prepared:
        """``runs``: (position in the chunk, scene index, overrides) of each run to load."""
        from ..engine.params import lane_matrices, shared_key, vehicle_geometry

        out = Prepared()
        groups: dict[tuple, tuple[dict, list, list]] = {}
        alone: list[tuple[int, int, dict]] = []
        for k, s, ov in runs:
            key, other, values = self._split(s, ov)
            g = groups.get(key)
            if g is None:
                g = groups[key] = (other, [], [])
            g[1].append((k, s, ov))
            g[2].append(values)
        batches: dict[tuple, list] = {}
        for key, (other, members, values) in groups.items():
            tpl = self._template(key, other)
            if tpl is None:
                alone += members
                continue
            template, leaves = tpl
            lanes = LaneSet.of(template, leaves, [list(col) for col in zip(*values)] if leaves else [])
            lanes.n = len(members)
            try:
                ok = lanes.check()
                good = np.nonzero(ok)[0]
                alone += [members[i] for i in np.nonzero(~ok)[0]]
                if not len(good):
                    continue
                sub = lanes.subset(good) if len(good) < lanes.n else lanes
                params, state, steps = lane_matrices(sub)
            except Opaque:
                alone += members
                continue
            described = [(template.scene.name, vehicle_geometry(sub.views(k)[0])) for k in range(sub.n)] \
                if self.geometry else None
            batches.setdefault(shared_key(template), []).append(
                (template, params, state, steps, [members[i][0] for i in good], described))
        for parts in batches.values():
            out.launches.append(Launch(parts[0][0], np.concatenate([p[1] for p in parts]),
                                       np.concatenate([p[2] for p in parts]), max(p[3] for p in parts),
                                       [k for p in parts for k in p[4]],
                                       [g for p in parts for g in p[5]] if self.geometry else None))
        for k, s, ov in sorted(alone, key=lambda r: r[0]):
            try:
                ls = load_scene(self.files[s], ov, self.vehicle)
            except ConfigError as exc:
                out.invalid[k] = one_line(exc)
                continue
            out.loaded.append(ls)
            out.loaded_lanes.append(k)
        return out
