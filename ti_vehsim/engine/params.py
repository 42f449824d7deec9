"""Specs -> one batch's host arrays: each vehicle's parameters and initial state, gathered from the
subsystems (each converts its own part of the validated vehicle and scene, ``model/<subsystem>.py``),
and the scene's shared program (sectors, road, path).

:func:`lane_matrices` does it for a whole :class:`~ti_vehsim.config.lanes.LaneSet` at once: each
subsystem's conversion is called once with the overridden values as arrays over the lanes (numpy
broadcasts the arithmetic, so each lane's numbers are the ones the conversion of that lane alone
gives, bit for bit); a subsystem that reads no overridden value keeps the template's row, and one
whose conversion does not take arrays (a branch on a value, a loop over gears) is converted lane by
lane. Three lanes of every vectorised group are checked against the lane-by-lane conversion.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ..config.lanes import LaneSet, Opaque
from ..model import aero, step
from .layout import PARAM_GROUPS, PARAM_LAYOUT, PARAM_WIDTH, STATE_GROUPS, STATE_LAYOUT, STATE_WIDTH, pack_host

_PARAM_SOURCES = tuple((g.name, frozenset(g.names()), step.params if g is step.PARAMS else
                        {m.PARAMS.name: m for m in step.SUBSYSTEMS}[g.name].params) for g in PARAM_GROUPS)
_STATE_SOURCES = tuple((g, getattr({m.STATE.name: m for m in step.SUBSYSTEMS}.get(g.name), "initial_state", None))
                       for g in STATE_GROUPS)


def lane_params(vehicle, scene) -> dict[str, dict]:
    """Every parameter group of one vehicle in one scene: ``{group: {member: value}}`` (SI)."""
    out = {}
    for name, members, convert in _PARAM_SOURCES:
        row = convert(vehicle, scene)
        if row.keys() != members:  # a subsystem's conversion and its declaration disagree: a bug, not input
            raise AssertionError(f"{name}: params() gives {sorted(row)}, the group declares {sorted(members)}")
        out[name] = row
    return out


def initial_state(vehicle, scene) -> dict[str, dict]:
    """State at t = 0: zeros, and what each subsystem starts with (speed, gear, fuel, pose on a track)."""
    out = {}
    for g, init in _STATE_SOURCES:
        row = g.zeros()
        if init is not None:
            row.update(init(vehicle, scene))
        out[g.name] = row
    return out


def batch_rows(loaded: Sequence, slot_of) -> tuple[list[dict], list[dict], int]:
    """Runs that share a batch (``LoadedScene``s): each one's parameters (with ``run.trace_slot =
    slot_of(lane)``), its initial state, and the batch's step budget (the longest ``max_time``)."""
    prow, srow = [], []
    for lane, ls in enumerate(loaded):
        row = lane_params(ls.vehicle, ls.scene)
        row["run"]["trace_slot"] = slot_of(lane)
        prow.append(row)
        srow.append(initial_state(ls.vehicle, ls.scene))
    max_steps = max(int(math.ceil(ls.scene.limits.max_time / ls.scene.dt)) + 2 for ls in loaded)
    return prow, srow, max_steps


def vehicle_geometry(v) -> dict[str, Any]:
    """What the viewer draws a vehicle spec's car from."""
    kf, kr = aero.axle_downforce(v.aero)
    return {
        "wheelbase": v.geometry.wheelbase, "track_front": v.geometry.track_front,
        "track_rear": v.geometry.track_rear, "cg_to_front_axle": v.cg.x, "cg_height": v.cg.z,
        "wheel_radius": v.tyre.loaded_radius, "has_downforce": (kf + kr) > 0.0,
    }


def shared_key(loaded) -> tuple:
    """What must be equal for two runs to share a batch: everything the batch's shared fields hold
    (sector program, road, path/track), not what is per vehicle."""
    sc = loaded.scene
    road = sc.road.model_dump(exclude={"seed", "height"})
    track = sc.track.model_dump_json() if sc.track is not None else None
    return (repr(sc.manoeuvre.model_dump(exclude={"initial_speed"})), repr(road), track)


def trace_length(max_steps: int, prow: Sequence[dict]) -> int:
    """Trace samples to allocate per traced run: every ``trace_every`` steps, the first and the last."""
    return max(int(math.ceil(max_steps / r["run"]["trace_every"])) + 3 for r in prow)



def _state_row(group, init):
    def convert(vehicle, scene) -> dict:
        row = group.zeros()
        if init is not None:
            row.update(init(vehicle, scene))
        return row
    return convert


_LANE_SOURCES = (
    tuple((name, convert, [e for e in PARAM_LAYOUT if e[0] == name]) for name, _, convert in _PARAM_SOURCES),
    tuple((g.name, _state_row(g, init), [e for e in STATE_LAYOUT if e[0] == g.name]) for g, init in _STATE_SOURCES),
)


def _place(out: np.ndarray, row: dict, entries: list, n: int) -> bool:
    """Write one group's converted values (numbers, per-lane arrays) into ``out`` (n, width); False
    where a value's shape is neither one value nor one per lane."""
    for _, name, off, w, _ in entries:
        a = np.asarray(row[name])
        if a.dtype.kind not in "biuf":
            return False
        if w == 0:
            if a.shape not in ((), (n,)):
                return False
            out[:, off] = a
        else:
            if a.shape not in ((w,), (n, w)):
                return False
            out[:, off:off + w] = a
    return True


def _group_rows(out: np.ndarray, lanes: LaneSet, convert, entries: list) -> None:
    n = lanes.n
    cols = [c for e in entries for c in range(e[2], e[2] + max(e[3], 1))]
    one = np.empty((1, out.shape[1]))

    def lane_row(k: int) -> np.ndarray:
        if not _place(one, convert(*lanes.views(k)), entries, 1):
            raise AssertionError(f"{entries[0][0]}: a conversion gave a value of the wrong shape")
        return one[0, cols]

    reads: list = []
    try:
        row = convert(*lanes.views(None, reads))
    except Opaque:
        raise
    except Exception:  # noqa: BLE001 - a conversion written for numbers only: convert lane by lane
        row = None
    if row is not None and not reads:
        return  # it reads no overridden value: the template's row stands
    block = np.empty_like(out)
    if row is not None and _place(block, row, entries, n) and \
            all(lane_row(k).tobytes() == block[k, cols].tobytes() for k in sorted({0, n // 2, n - 1})):
        out[:, cols] = block[:, cols]
        return
    for k in range(n):
        out[k, cols] = lane_row(k)


def lane_matrices(lanes: LaneSet) -> tuple[np.ndarray, np.ndarray, int]:
    """The packed (n, PARAM_WIDTH) parameters and (n, STATE_WIDTH) initial state of the lanes, and
    their step budget (the longest ``max_time``), equal to ``batch_rows`` of each lane's scene
    loaded on its own. Raises :class:`~ti_vehsim.config.lanes.Opaque` where a conversion asks a
    spec for what the lanes' views cannot answer."""
    t, n = lanes.template, lanes.n
    out = []
    for sources, lay, width, rows in ((_LANE_SOURCES[0], PARAM_LAYOUT, PARAM_WIDTH, lane_params),
                                      (_LANE_SOURCES[1], STATE_LAYOUT, STATE_WIDTH, initial_state)):
        M = np.repeat(pack_host([rows(t.vehicle, t.scene)], lay, width), n, axis=0)
        for _, convert, entries in sources:
            _group_rows(M, lanes, convert, entries)
        out.append(M)
    _, scene = lanes.views()
    steps = np.ceil(np.asarray(scene.limits.max_time, dtype=np.float64) / np.asarray(scene.dt, dtype=np.float64))
    return out[0], out[1], int(np.max(steps)) + 2
