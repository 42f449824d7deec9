"""Device data layout: per-vehicle parameters, state and on-the-fly metrics as Taichi structs.

Types are built after ``ti.init`` by :func:`make_types`, so that f32 and f64 builds share one
definition. Member names are the contract between ``engine.params`` (host), ``model`` (device
physics) and ``engine.batch`` (download into numpy/pandas).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..model.powertrain import MAX_GEARS, MAX_TABLE

VEC4 = "vec4"
I32 = "i32"
REAL = "real"

PARAM_MEMBERS: dict[str, object] = {
    # masses and inertia
    "m_dry": REAL, "m_s": REAL, "fuel0": REAL, "ix": REAL, "iy": REAL, "iz": REAL,
    "cg_h": REAL, "wheelbase": REAL, "xc": VEC4, "yc": VEC4, "m_u": VEC4,
    # ride
    "ks": VEC4, "cs": VEC4, "kt": REAL, "ct": REAL, "ft0": VEC4,
    # tyre and wheel
    "radius": REAL, "iw": REAL, "t_bear": REAL, "tcc": REAL, "slide": REAL,
    "mux": REAL, "muy": REAL, "pload": REAL, "fz0": REAL,
    "b_x": REAL, "c_x": REAL, "e_x": REAL, "b_y": REAL, "c_y": REAL, "e_y": REAL,
    # powertrain
    "n_tq": I32, "tq_rpm": ("vec", MAX_TABLE), "tq_val": ("vec", MAX_TABLE), "rev_limit": REAL,
    "clutch_rpm": REAL, "i_engine": REAL, "ratios": ("vec", MAX_GEARS), "n_gears": I32,
    "upshift_rpm": REAL, "downshift_rpm": REAL, "shift_time": REAL, "eff": REAL,
    "driven": VEC4, "n_driven": REAL, "fuel_rate": REAL,
    # brakes and aero
    "tb": VEC4, "k_drag": REAL, "k_df_f": REAL, "k_df_r": REAL,
    # driver
    "tc_model": I32, "tc_slip": REAL, "tc_aggr": REAL, "abs_model": I32, "abs_slip": REAL,
    "abs_aggr": REAL, "csag": REAL, "max_steer": REAL, "steer_rate": REAL, "preview_time": REAL,
    "min_preview": REAL, "speed_gain": REAL, "reaction_time": REAL,
    # per-vehicle scene settings
    "dt": REAL, "v0": REAL, "seed": I32, "road_height": REAL, "max_time": REAL, "lift_time": REAL,
    "spin_limit": REAL, "max_speed": REAL, "max_yaw_rate": REAL, "off_track_margin": REAL,
    "n_sectors": I32, "trace_every": I32, "trace_slot": I32, "plan_margin": REAL,
    "grip": VEC4, "w_driven": REAL, "k_df_driven": REAL,
    # model structure (runtime switches: one compiled kernel serves every scene and vehicle)
    "tyre_model": I32, "road_profile": I32, "road_time": I32, "hold_still": I32, "has_path": I32,
}

STATE_MEMBERS: dict[str, object] = {
    "x": REAL, "y": REAL, "yaw": REAL, "vx": REAL, "vy": REAL, "yaw_rate": REAL,
    "z": REAL, "vz": REAL, "roll": REAL, "roll_rate": REAL, "pitch": REAL, "pitch_rate": REAL,
    "zu": VEC4, "vzu": VEC4, "omega": VEC4, "spin": VEC4, "zr_prev": VEC4, "zr": VEC4,
    "steer": REAL, "drift": REAL, "drift_rate": REAL, "gear": I32, "shift_timer": REAL,
    "sector": I32, "t_sector": REAL, "path_idx": I32, "path_s": REAL, "laps": I32, "lateral_error": REAL,
    "next_split": I32,
    "distance": REAL, "t": REAL, "fuel": REAL, "status": I32, "status_time": REAL, "lift_timer": VEC4,
    "n_trace": I32, "step": I32, "throttle": REAL, "brake": REAL, "rpm": REAL, "ax": REAL, "ay": REAL,
    "fz": VEC4, "fx": VEC4, "fy": VEC4, "slip_ratio": VEC4, "slip_tan": VEC4,
}

METRIC_MEMBERS: tuple[str, ...] = (
    "distance", "top_speed", "max_lateral_accel", "max_longitudinal_accel", "max_braking_decel",
    "min_wheel_load", "max_wheel_load", "max_roll", "max_pitch", "max_slip_angle", "max_slip_ratio",
    "max_drift", "final_speed", "sim_time", "fuel_used", "time_off_track", "max_lateral_error",
    "us_n", "us_sx", "us_sy", "us_sxx", "us_sxy", "min_speed", "plan_lap_time",
)

SECTOR_MEMBERS: dict[str, object] = {
    "steer_mode": I32, "y_target": REAL, "steer": REAL, "yaw_limit": REAL,
    "counter": I32, "throttle": REAL, "brake": REAL, "speed": REAL, "ramp": REAL, "plan": I32,
    "exit_kind": I32, "exit_value": REAL,
}


def finish_metrics(m: dict) -> dict:
    """Host-side finish of the downloaded metrics: the device keeps the largest |tan(slip angle)|
    (atan is monotonic, so one atan at the end replaces four per step)."""
    m["max_slip_angle"] = np.arctan(m["max_slip_angle"])
    return m


# Trace channels, in order (docs/CONTRACTS.md). Per-wheel channels take the suffixes below.
WHEELS = ("fl", "fr", "rl", "rr")
TRACE_SCALARS = ("t", "x", "y", "yaw", "z", "vz", "roll", "roll_rate", "pitch", "pitch_rate", "vx", "vy",
                 "speed", "yaw_rate", "ax", "ay", "steer", "throttle", "brake", "gear", "rpm", "distance",
                 "lateral_error", "fuel")
TRACE_WHEEL = ("fz", "fx", "fy", "omega", "spin", "zu", "vzu", "zr", "slip_angle", "slip_ratio")
TRACE_CHANNELS = TRACE_SCALARS + tuple(f"{q}_{w}" for q in TRACE_WHEEL for w in WHEELS)


def layout(members: dict[str, object]) -> tuple[list[tuple[str, int, int, bool]], int]:
    """Column layout of a packed host matrix: (name, offset, width (0 = scalar), is_int), total width."""
    out, off = [], 0
    for name, kind in members.items():
        width = 4 if kind == VEC4 else (kind[1] if isinstance(kind, tuple) else 0)
        out.append((name, off, width, kind == I32))
        off += max(width, 1)
    return out, off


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


def make_types(real) -> DeviceTypes:
    mk = lambda members: ti.types.struct(**{k: _member_type(v, real) for k, v in members.items()})  # noqa: E731
    return DeviceTypes(
        real=real,
        params=mk(PARAM_MEMBERS),
        state=mk(STATE_MEMBERS),
        metrics=mk({k: REAL for k in METRIC_MEMBERS}),
        sector=mk(SECTOR_MEMBERS),
    )
