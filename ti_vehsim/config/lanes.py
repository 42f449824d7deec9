"""One validated scene over many lanes: numeric overrides checked and applied as arrays.

The runs of a sweep chunk mostly differ in a few numbers (a driver mass, a CG height). A
:class:`LaneSet` holds a *template* (the scene loaded and validated once, with the runs' other
overrides) and, per numeric override path, one value per lane. :meth:`LaneSet.check` tells which
lanes pass exactly the checks that validating each lane's whole scene would make: the field's type
and bounds (numpy over the column) and the validators of every model along the path (called on a
view of the lane, only for the validators that read an overridden value; a validator made of
elementwise checks, ``schema.cross_checks``, once on a view over all lanes). A lane it refuses is
loaded on its own by the caller, so the error message is the full validation's, word for word.

:meth:`LaneSet.views` gives the template's specs with the overridden leaves as arrays over the lanes
(or, for one lane, its numbers), for the conversions to parameters (``engine.params.lane_matrices``).
A view refuses (:class:`Opaque`) what it cannot answer for every lane: a method or property of a
spec that holds an override, which could read the template's value instead of the lane's.
"""

from __future__ import annotations

import inspect
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Sequence

import annotated_types as at
import numpy as np
from pydantic import BaseModel
from pydantic.types import AllowInfNan
from pydantic.fields import FieldInfo

from .load import LoadedScene, parse_path

_BOUNDS = {at.Gt: ("gt", np.greater), at.Ge: ("ge", np.greater_equal), at.Lt: ("lt", np.less),
           at.Le: ("le", np.less_equal)}


class Opaque(Exception):
    """A spec's method or property asked for under an override: its value could be the template's."""


@dataclass(frozen=True)
class Leaf:
    """A numeric field that an override sets: where it is, its type and bounds, and the models on its
    path (root first), whose validators may read it."""
    path: str
    in_vehicle: bool
    parts: tuple[str, ...]          # below the vehicle / scene root
    kind: type                      # float or int
    bounds: tuple[tuple[Any, Any], ...]  # (numpy comparison, bound)
    models: tuple[tuple[tuple[str, ...], type], ...]  # (parts of the model, its class)


def _number(fi: FieldInfo) -> tuple[type | None, tuple]:
    """(float or int, bounds) of a plain number field (also ``Optional``), else (None, ())."""
    ann, meta = fi.annotation, list(fi.metadata)
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) != 1:
            return None, ()
        ann = args[0]
    if typing.get_origin(ann) is typing.Annotated:
        ann, *extra = typing.get_args(ann)
        for e in extra:
            meta += e.metadata if isinstance(e, FieldInfo) else [e]
    if ann not in (float, int):
        return None, ()
    bounds = []
    for m in meta:
        if type(m) in _BOUNDS:
            name, op = _BOUNDS[type(m)]
            bounds.append((op, getattr(m, name)))
        elif not isinstance(m, AllowInfNan):  # every value must be finite here anyway
            return None, ()
    return ann, tuple(bounds)


def _validators_replayable(cls: type[BaseModel]) -> bool:
    dec = cls.__pydantic_decorators__
    return all(d.info.mode == "after" for d in dec.model_validators.values()) and \
        all(d.info.mode == "after" for d in dec.field_validators.values()) and not dec.root_validators \
        and not dec.validators


def leaf(loaded: LoadedScene, path: str) -> Leaf | None:
    """The numeric leaf that ``path`` overrides in this scene, or None where a lane could not be
    checked or applied as a number in an array (an index, a model between, a validator that runs
    before the fields, a field that is not a plain number)."""
    parts = parse_path(path)
    if any(isinstance(p, int) for p in parts):
        return None
    in_vehicle = parts[0] == "vehicle" and len(parts) > 1
    node: Any = loaded.vehicle if in_vehicle else loaded.scene
    rest = parts[1:] if in_vehicle else parts
    models = []
    for i, name in enumerate(rest):
        cls = type(node)
        if not isinstance(node, BaseModel) or name not in cls.model_fields or not _validators_replayable(cls):
            return None
        models.append((tuple(rest[:i]), cls))
        if i == len(rest) - 1:
            kind, bounds = _number(cls.model_fields[name])
            if kind is None:
                return None
            return Leaf(path, in_vehicle, tuple(rest), kind, bounds, tuple(models))
        node = getattr(node, name)
    return None


@dataclass
class _Column:
    array: np.ndarray
    values: list  # the same numbers as Python scalars (what a validated spec holds)


_FIELDS: dict[type, frozenset] = {}


class LaneView:
    """A spec seen over the lanes: an overridden leaf is an array (``lane`` None) or the lane's number."""

    __slots__ = ("_obj", "_tree", "_lane", "_reads")

    def __init__(self, obj: Any, tree: dict, lane: int | None, reads: list | None) -> None:
        self._obj, self._tree, self._lane, self._reads = obj, tree, lane, reads

    def __getattr__(self, name: str) -> Any:
        sub = self._tree.get(name)
        if isinstance(sub, dict):
            return LaneView(getattr(self._obj, name), sub, self._lane, self._reads)
        if sub is not None:
            if self._reads is not None:
                self._reads.append(name)
            return sub.array if self._lane is None else sub.values[self._lane]
        cls = type(self._obj)
        fields = _FIELDS.get(cls)
        if fields is None:
            fields = _FIELDS[cls] = frozenset(cls.model_fields)
        if name not in fields:
            raise Opaque(f"{cls.__name__}.{name}")
        return getattr(self._obj, name)


@dataclass
class LaneSet:
    """The template scene and, per overridden numeric leaf, one value per lane."""
    template: LoadedScene
    leaves: list[Leaf]
    columns: list[_Column]
    n: int
    _trees: tuple[dict, dict] = field(default=None, repr=False)  # type: ignore[assignment]

    @classmethod
    def of(cls, template: LoadedScene, leaves: Sequence[Leaf], values: Sequence[Sequence]) -> LaneSet:
        """``values[j]``: the lanes' values of ``leaves[j]``; a value of the wrong type is kept as NaN
        (its lane fails :meth:`check`)."""
        cols = [_column(lf, v) for lf, v in zip(leaves, values)]
        n = len(values[0]) if values else 0
        return cls(template, list(leaves), cols, n)

    def subset(self, lanes: Sequence[int] | np.ndarray) -> LaneSet:
        idx = np.asarray(lanes, dtype=np.int64)
        cols = [_Column(c.array[idx], [c.values[i] for i in idx]) for c in self.columns]
        return LaneSet(self.template, self.leaves, cols, len(idx))

    # --- views -----------------------------------------------------------------------------------
    def _tree(self, vehicle: bool) -> dict:
        if self._trees is None:
            trees: tuple[dict, dict] = ({}, {})
            for lf, col in zip(self.leaves, self.columns):
                node = trees[0 if lf.in_vehicle else 1]
                for p in lf.parts[:-1]:
                    node = node.setdefault(p, {})
                node[lf.parts[-1]] = col
            self._trees = trees
        return self._trees[0 if vehicle else 1]

    def views(self, lane: int | None = None, reads: list | None = None) -> tuple[Any, Any]:
        """(vehicle, scene) with the overridden leaves as arrays over the lanes (``lane`` None) or as
        that lane's numbers; ``reads`` collects the overridden leaves read."""
        t = self.template
        vt, st = self._tree(True), self._tree(False)
        return (LaneView(t.vehicle, vt, lane, reads) if vt else t.vehicle,
                LaneView(t.scene, st, lane, reads) if st else t.scene)

    def value(self, root: Any, parts: tuple[str, ...]) -> Any:
        node = root
        for p in parts:
            node = getattr(node, p)
        return node

    # --- checks ----------------------------------------------------------------------------------
    def check(self) -> np.ndarray:
        """Which lanes a full validation of their scene would accept. Raises :class:`Opaque` where a
        validator asks a spec for what a view cannot answer."""
        ok = np.ones(self.n, dtype=bool)
        for lf, col in zip(self.leaves, self.columns):
            a = col.array
            with np.errstate(invalid="ignore"):
                good = np.isfinite(a) if lf.kind is float else np.ones(self.n, dtype=bool)
                for op, bound in lf.bounds:
                    good &= op(a, bound)
            ok &= good
            ok &= np.asarray([v is not None for v in col.values], dtype=bool)
        seen = set()
        for lf in self.leaves:
            for parts, cls in lf.models:
                key = (lf.in_vehicle, parts)
                if key in seen:
                    continue
                seen.add(key)
                for run, lanes_bad in _validator_calls(cls):
                    self._replay(run, lanes_bad, lf.in_vehicle, parts, ok)
        return ok

    def _replay(self, run, lanes_bad, in_vehicle: bool, parts: tuple[str, ...], ok: np.ndarray) -> None:
        lanes = np.nonzero(ok)[0]
        if not len(lanes):
            return
        if lanes_bad is not None:  # elementwise checks: every lane in one call, over the arrays
            v, s = self.views()
            with np.errstate(invalid="ignore"):
                ok &= ~np.broadcast_to(np.asarray(lanes_bad(self.value(v if in_vehicle else s, parts)), dtype=bool),
                                       ok.shape)
            return
        reads: list = []
        v, s = self.views(int(lanes[0]), reads)
        try:
            run(self.value(v if in_vehicle else s, parts))
        except Opaque:
            raise
        except Exception:  # noqa: BLE001 - a validator's refusal, whatever it raises
            ok[lanes[0]] = False
        if not reads:  # it read no overridden value: its answer is the template's, which passed
            ok[lanes[0]] = True
            return
        for k in lanes[1:]:
            v, s = self.views(int(k))
            try:
                run(self.value(v if in_vehicle else s, parts))
            except Exception:  # noqa: BLE001
                ok[k] = False


def _column(lf: Leaf, values: Sequence) -> _Column:
    """The values as the validated field would hold them (a float field holds float(int)); a value
    that is not of the field's type becomes None (and NaN / 0 in the array)."""
    out = []
    for v in values:
        t = type(v)
        if lf.kind is float and t in (float, int) and (t is float or abs(v) < 2 ** 53):
            out.append(float(v))
        elif lf.kind is int and t is int and -(2 ** 63) <= v < 2 ** 63:
            out.append(v)
        else:
            out.append(None)
    if lf.kind is float:
        arr = np.array([math.nan if v is None else v for v in out], dtype=np.float64)
    else:
        arr = np.array([0 if v is None else v for v in out], dtype=np.int64)
    return _Column(arr, out)


def _validator_calls(cls: type[BaseModel]) -> list:
    """(``run(model_view)``, ``lanes_bad``) for each "after" validator of the model class: ``run``
    replays it on one lane's view; ``lanes_bad(view over lanes)`` says at once which lanes it refuses,
    where the validator is made of elementwise checks (``schema.cross_checks``), else None."""
    dec = cls.__pydantic_decorators__
    out = []
    for d in dec.model_validators.values():
        out.append((lambda view, f=d.func: f(view), getattr(d.func, "lanes_bad", None)))
    names = list(cls.model_fields)
    for d in dec.field_validators.values():
        fields = names if "*" in d.info.fields else list(d.info.fields)
        takes_info = len(inspect.signature(d.func).parameters) >= 2
        for name in fields:
            def run(view, f=d.func, name=name, takes_info=takes_info):
                value = getattr(view, name)
                if takes_info:
                    before = names[: names.index(name)]
                    f(value, _Info({k: getattr(view, k) for k in before}))
                else:
                    f(value)
            out.append((run, None))
    return out


@dataclass
class _Info:
    """What a field validator is given about the fields validated before its own."""
    data: dict
    context: Any = None
    config: Any = None
    mode: str = "python"
    field_name: str | None = None
