"""Device data layout, generated from the subsystems' declarations (``ti_vehsim.model.declare``).

* ``PARAM_GROUPS`` / ``STATE_GROUPS``: one group per subsystem, in ``model.step.SUBSYSTEMS`` order
  plus the step's own ``run`` / ``clock``; on the device a nested struct (``p.tyre.mu_x``,
  ``s.chassis.vx``), structure-of-arrays over the lanes.
* the packed host layout of the upload and download (one float64 matrix per transfer): entries
  ``(group, name, offset, width, is_int)``, width 0 for a scalar;
* ``TRACE_CHANNELS``: the trace's columns, scalars first, then the per-wheel channels.

Types are built after ``ti.init`` by :func:`make_types`, so the f32 and f64 builds share one definition.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import taichi as ti

from ..model import declare, driver, measure, step
from ..model.declare import I32, REAL, VEC4, Group

PARAM_GROUPS: tuple[Group, ...] = tuple(m.PARAMS for m in step.SUBSYSTEMS if m.PARAMS.members) + (step.PARAMS,)
STATE_GROUPS: tuple[Group, ...] = (step.STATE,) + tuple(m.STATE for m in step.SUBSYSTEMS if m.STATE.members)
METRIC_GROUP = measure.ACCUMULATORS
SECTOR_GROUP = driver.SECTOR

CHANNELS = tuple(c for m in (step,) + step.SUBSYSTEMS for c in m.TRACE)
CHANNELS = tuple(c for c in CHANNELS if not c.per_wheel) + tuple(c for c in CHANNELS if c.per_wheel)
TRACE_CHANNELS: tuple[str, ...] = tuple(col for c in CHANNELS for col in c.columns())
N_CHANNELS = len(TRACE_CHANNELS)


def _entries(groups: Sequence[Group] | Group, nested: bool = True) -> tuple[list[tuple], int]:
    groups = (groups,) if isinstance(groups, Group) else tuple(groups)
    out, off = [], 0
    for g in groups:
        for m in g.members:
            w = declare.width(m.kind)
            out.append((g.name if nested else None, m.name, off, w, m.is_int))
            off += max(w, 1)
    return out, off


PARAM_LAYOUT, PARAM_WIDTH = _entries(PARAM_GROUPS)
STATE_LAYOUT, STATE_WIDTH = _entries(STATE_GROUPS)
METRIC_LAYOUT, METRIC_WIDTH = _entries(METRIC_GROUP, nested=False)
SECTOR_LAYOUT, SECTOR_WIDTH = _entries(SECTOR_GROUP, nested=False)


@dataclass(frozen=True)
class DeviceTypes:
    real: object
    params: object
    state: object
    metrics: object
    sector: object


def _member_type(kind: object, real):
    if kind == REAL:
        return real
    if kind == I32:
        return ti.i32
    if kind == VEC4:
        return ti.types.vector(4, real)
    if isinstance(kind, tuple) and kind[0] == "vec":
        return ti.types.vector(kind[1], real)
    raise TypeError(kind)


def struct_type(group: Group, real):
    """The device struct of one group of members (a nested member of the params or state struct)."""
    return ti.types.struct(**{m.name: _member_type(m.kind, real) for m in group.members})


def make_types(real) -> DeviceTypes:
    return DeviceTypes(
        real=real,
        params=ti.types.struct(**{g.name: struct_type(g, real) for g in PARAM_GROUPS}),
        state=ti.types.struct(**{g.name: struct_type(g, real) for g in STATE_GROUPS}),
        metrics=struct_type(METRIC_GROUP, real),
        sector=struct_type(SECTOR_GROUP, real),
    )


def column(lay: list, group: str | None, name: str) -> int:
    """The column of member ``group.name`` (a scalar) in a packed matrix of layout ``lay``."""
    (off,) = [e[2] for e in lay if e[0] == group and e[1] == name and e[3] == 0]
    return off


def pack_host(rows: Sequence[dict], lay: list, width: int) -> np.ndarray:
    """Per-vehicle nested dicts ``{group: {member: value}}`` -> one (n, width) float64 matrix."""
    n = len(rows)
    out = np.zeros((n, width))
    for group, name, off, w, _ in lay:
        col = [r[group][name] for r in rows] if group is not None else [r[name] for r in rows]
        a = np.asarray(col, dtype=np.float64)
        if w == 0:
            out[:, off] = a
        else:
            out[:, off:off + w] = a.reshape(n, w)
    return out


def unpack_host(A: np.ndarray, lay: list) -> dict:
    """A downloaded (n, width) matrix -> ``{group: {member: array}}`` (flat ``{member: array}`` for a
    layout without groups)."""
    out: dict = {}
    for group, name, off, w, is_int in lay:
        col = (A[:, off].astype(np.int64) if is_int else A[:, off].copy()) if w == 0 else A[:, off:off + w].copy()
        if group is None:
            out[name] = col
        else:
            out.setdefault(group, {})[name] = col
    return out
