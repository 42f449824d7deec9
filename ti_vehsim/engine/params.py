"""Specs -> device arrays: unit conversion, derived quantities (static corner loads, corner positions),
the scene's shared program (sectors, road, path) and each vehicle's initial state.

This is the only place where non-SI units (rpm, degrees) are converted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..config.schema import MagicFormulaTyreSpec, SceneSpec, VehicleSpec
from ..model.common import DEG, RPM, G
from ..model.powertrain import MAX_GEARS, MAX_TABLE
from ..model.road import N_BANDS
from .types import I32, PARAM_MEMBERS, STATE_MEMBERS, VEC4

LIMIT_MODELS = {"exponential": 0, "linear": 1, "off": 2}
STEER_MODES = {"line": 0, "fixed": 1, "path": 2}
EXIT_KINDS = {"distance": 0, "x_above": 1, "y_above": 2, "y_below": 3, "speed_below": 4, "time": 5, "path": 6,
              "laps": 6}
ROAD_PROFILES = {"flat": 0, "step": 1, "sine": 2, "iso8608": 3}
# ISO 8608 degree of roughness Gd(n0) at n0 = 0.1 cycles/m, geometric mean of each class [m^3]
ISO8608_GD = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6, "F": 16384e-6,
              "G": 65536e-6, "H": 262144e-6}


@dataclass(frozen=True)
class Corners:
    """Corner geometry and static loads of one vehicle (FL, FR, RL, RR)."""

    xc: np.ndarray  # corner x from the CG (forward +) [m]
    yc: np.ndarray  # corner y from the CG (left +) [m]
    fs0: np.ndarray  # static suspension force (sprung weight on each corner) [N]
    ft0: np.ndarray  # static tyre load [N]
    m_sprung: float
    m_total: float


def corners(v: VehicleSpec) -> Corners:
    """Corner positions and the static loads from the lever rule (axle split by the CG's distance from
    each axle, left/right split by its lateral offset)."""
    L = v.geometry.wheelbase
    a = v.cg.x
    b = L - a
    tf, tr, cy = v.geometry.track_front, v.geometry.track_rear, v.cg.y
    m_s = v.mass.sprung + v.mass.driver + v.mass.fuel
    mu = np.array([v.mass.unsprung_front] * 2 + [v.mass.unsprung_rear] * 2)
    w_front, w_rear = m_s * G * b / L, m_s * G * a / L
    fs0 = np.array([
        w_front * (0.5 * tf + cy) / tf, w_front * (0.5 * tf - cy) / tf,
        w_rear * (0.5 * tr + cy) / tr, w_rear * (0.5 * tr - cy) / tr,
    ])
    return Corners(
        xc=np.array([a, a, -b, -b]),
        yc=np.array([0.5 * tf - cy, -0.5 * tf - cy, 0.5 * tr - cy, -0.5 * tr - cy]),
        fs0=fs0,
        ft0=fs0 + mu * G,
        m_sprung=m_s,
        m_total=m_s + mu.sum(),
    )


def vehicle_params(v: VehicleSpec) -> dict[str, object]:
    """Per-vehicle device parameters (SI, radians), keyed by ``PARAM_MEMBERS``."""
    c = corners(v)
    pt, tyre, drv = v.powertrain, v.tyre, v.driver
    mu = np.array([v.mass.unsprung_front] * 2 + [v.mass.unsprung_rear] * 2)
    ks = np.array([v.suspension.front.spring_rate] * 2 + [v.suspension.rear.spring_rate] * 2)
    cs = np.array([v.suspension.front.damping] * 2 + [v.suspension.rear.damping] * 2)
    n_tq = len(pt.torque_curve.rpm)
    if n_tq > MAX_TABLE:
        raise ValueError(f"powertrain.torque_curve has {n_tq} points; at most {MAX_TABLE} are supported")
    tq_rpm = np.full(MAX_TABLE, pt.torque_curve.rpm[-1], dtype=float)
    tq_val = np.full(MAX_TABLE, pt.torque_curve.torque[-1], dtype=float)
    tq_rpm[:n_tq] = pt.torque_curve.rpm
    tq_val[:n_tq] = pt.torque_curve.torque
    ratios = np.zeros(MAX_GEARS)
    ratios[: len(pt.gear_ratios)] = np.array(pt.gear_ratios) * pt.final_drive
    driven = {"rear": [0, 0, 1, 1], "front": [1, 1, 0, 0], "all": [1, 1, 1, 1]}[pt.driven_axle]
    bf = v.brakes.bias_front
    tb = v.brakes.max_torque * np.array([bf / 2, bf / 2, (1 - bf) / 2, (1 - bf) / 2])
    k_df_f, k_df_r = v.aero.axle_downforce()
    mf = tyre if isinstance(tyre, MagicFormulaTyreSpec) else None
    return {
        "m_dry": c.m_total - v.mass.fuel, "m_s": c.m_sprung - v.mass.fuel, "fuel0": v.mass.fuel,
        "ix": v.inertia.roll, "iy": v.inertia.pitch, "iz": v.inertia.yaw,
        "cg_h": v.cg.z, "wheelbase": v.geometry.wheelbase, "xc": c.xc, "yc": c.yc, "m_u": mu,
        "ks": ks, "cs": cs, "kt": tyre.vertical_stiffness, "ct": tyre.vertical_damping, "ft0": c.ft0,
        "radius": tyre.loaded_radius, "iw": tyre.wheel_inertia, "t_bear": tyre.bearing_friction,
        "tcc": tyre.tcc, "slide": 0.7 if mf else tyre.sliding_ratio,  # the thesis fit only (unused by MF)
        "mux": mf.mu_x if mf else 1.0, "muy": mf.mu_y if mf else 1.0,
        "pload": mf.load_sensitivity if mf else 0.0, "fz0": mf.nominal_load if mf else 1000.0,
        "b_x": mf.b_x if mf else 1.0, "c_x": mf.c_x if mf else 1.0, "e_x": mf.e_x if mf else 0.0,
        "b_y": mf.b_y if mf else 1.0, "c_y": mf.c_y if mf else 1.0, "e_y": mf.e_y if mf else 0.0,
        "n_tq": n_tq, "tq_rpm": tq_rpm, "tq_val": tq_val, "rev_limit": pt.rev_limit_rpm,
        "clutch_rpm": pt.clutch_rpm, "i_engine": pt.engine_inertia, "ratios": ratios,
        "n_gears": len(pt.gear_ratios), "upshift_rpm": pt.upshift_rpm,
        "downshift_rpm": pt.downshift_target_rpm, "shift_time": pt.shift_time, "eff": pt.efficiency,
        "driven": np.array(driven, dtype=float), "n_driven": float(sum(driven)),
        "fuel_rate": pt.fuel_consumption,
        "tb": tb, "k_drag": 0.5 * v.aero.air_density * v.aero.drag_coefficient * v.aero.frontal_area,
        "k_df_f": k_df_f, "k_df_r": k_df_r,
        "tc_model": LIMIT_MODELS[drv.traction_control.model], "tc_slip": drv.traction_control.max_slip_deg,
        "tc_aggr": drv.traction_control.aggression, "abs_model": LIMIT_MODELS[drv.anti_lock.model],
        "abs_slip": drv.anti_lock.max_slip_deg, "abs_aggr": drv.anti_lock.aggression,
        "csag": drv.counter_steer_gain, "max_steer": drv.max_steer_deg * DEG,
        "steer_rate": drv.max_steer_rate_deg_s * DEG, "preview_time": drv.preview_time,
        "min_preview": drv.min_preview, "speed_gain": drv.speed_gain, "reaction_time": drv.reaction_time,
        "tyre_model": 0 if tyre.model == "thesis_hoosier" else 1,
        "grip": np.array(grip_line(v)), "w_driven": float((c.ft0 * np.array(driven)).sum()),
        "k_df_driven": (k_df_f if driven[0] else 0.0) + (k_df_r if driven[2] else 0.0),
    }


def scene_params(scene: SceneSpec, trace_hz: float | None = None) -> dict[str, object]:
    """Per-vehicle scene settings (things a sweep may vary lane by lane)."""
    lim = scene.limits
    hz = trace_hz or scene.trace_hz
    return {
        "dt": scene.dt, "v0": scene.manoeuvre.initial_speed, "seed": scene.road.seed,
        "road_height": scene.road.height, "max_time": lim.max_time, "lift_time": lim.lift_off_time,
        "spin_limit": lim.spin_drift_deg * DEG, "max_speed": lim.max_speed, "max_yaw_rate": lim.max_yaw_rate,
        "off_track_margin": 2.0, "n_sectors": len(scene.manoeuvre.sectors),
        "trace_every": max(1, int(round(1.0 / (hz * scene.dt)))), "trace_slot": -1,
        "road_profile": ROAD_PROFILES[scene.road.profile], "road_time": int(scene.road.input == "time"),
        "hold_still": int(scene.manoeuvre.hold_still),
        "has_path": int(scene.manoeuvre.circle is not None or scene.track is not None),
        "plan_margin": scene.manoeuvre.plan_margin,
    }


def sector_arrays(scene: SceneSpec, path: PathArrays) -> dict[str, np.ndarray]:
    secs = scene.manoeuvre.sectors
    out: dict[str, list] = {k: [] for k in ("steer_mode", "y_target", "steer", "yaw_limit",
                                           "counter", "throttle", "brake", "speed", "ramp", "plan",
                                           "exit_kind", "exit_value")}
    for s in secs:
        neg = s.exit.kind in ("y_below", "speed_below")
        out["steer_mode"].append(STEER_MODES[s.steer])
        out["y_target"].append(s.y_target)
        out["steer"].append(s.steer_deg * DEG)
        out["yaw_limit"].append(s.yaw_limit_deg * DEG if s.yaw_limit_deg is not None else -1.0)
        out["counter"].append(int(s.counter_steer))
        out["throttle"].append(s.throttle)
        out["brake"].append(s.brake)
        out["speed"].append(s.speed if s.speed is not None else -1.0)
        out["ramp"].append(s.speed_ramp)
        out["plan"].append(int(s.follow_speed_plan))
        value = s.exit.value
        if s.exit.kind == "laps":  # laps of a closed track, or the whole of an open one
            value = s.exit.value * path.length if path.closed else path.ds * (len(path.x) - 1.5) * min(s.exit.value, 1.0)
        out["exit_kind"].append(EXIT_KINDS[s.exit.kind])
        out["exit_value"].append(-value if neg else value)
    return {k: np.array(v) for k, v in out.items()}


def road_arrays(scene: SceneSpec) -> dict[str, np.ndarray | float]:
    r = scene.road
    n = np.geomspace(0.011, 2.83, N_BANDS + 1)
    centre = np.sqrt(n[:-1] * n[1:])
    gd = ISO8608_GD[r.roughness_class] * (centre / 0.1) ** -2.0
    amp = np.sqrt(2.0 * gd * np.diff(n))
    mask = {"both": [1, 1, 1, 1], "left": [1, 0, 1, 0], "right": [0, 1, 0, 1]}[r.sides]
    ramp = r.step_length if r.step_length is not None else (0.01 if r.input == "time" else 0.05)
    return {"at": r.at, "frequency": r.frequency, "wavelength": r.wavelength, "ramp": ramp, "band_amp": amp,
            "band_n": centre, "side_mask": np.array(mask, dtype=float)}


@dataclass(frozen=True)
class PathArrays:
    """The reference path at uniform station spacing ``ds``, and the timing boundaries along it."""

    x: np.ndarray
    y: np.ndarray
    curvature: np.ndarray
    w: np.ndarray
    ds: float
    closed: bool
    length: float
    bounds: np.ndarray  # path distances where split times are taken (sector and lap boundaries)
    sector_bounds: np.ndarray  # [0, *sectors, length] of one lap
    timed_sectors: tuple[int, ...] = ()


MAX_SPLITS = 128


def _laps_needed(scene: SceneSpec) -> float:
    laps = 1.0
    for s in scene.manoeuvre.sectors:
        if s.exit.kind == "laps":
            laps = max(laps, s.exit.value)
    return laps


def path_arrays(scene: SceneSpec) -> PathArrays:
    """The reference path for ``steer: path``: the scene's track, or the circle of ISO 4138."""
    if scene.track is not None:
        g = scene.track.geometry()
        bounds_lap = g.sector_bounds
        n_laps = int(math.ceil(_laps_needed(scene))) if g.closed else 1
        bounds = np.unique(np.concatenate([bounds_lap[1:] + k * g.length for k in range(n_laps)]))
        return PathArrays(x=np.array(g.x), y=np.array(g.y), curvature=np.array(g.curvature),
                          w=np.array(g.width), ds=float(g.ds), closed=bool(g.closed), length=float(g.length),
                          bounds=bounds[:MAX_SPLITS], sector_bounds=bounds_lap,
                          timed_sectors=tuple(g.timed_sectors))
    circ = scene.manoeuvre.circle
    if circ is None:
        z = np.zeros(2)
        return PathArrays(x=np.array([0.0, 1.0]), y=z, curvature=z, w=np.full(2, 1e6), ds=1.0, closed=False,
                          length=1.0, bounds=np.zeros(0), sector_bounds=np.array([0.0, 1.0]))
    ds = 0.25
    n = max(int(round(2 * math.pi * circ.radius / ds)), 16)
    ds = 2 * math.pi * circ.radius / n
    th = np.arange(n) * ds / circ.radius
    sgn = 1.0 if circ.direction == "left" else -1.0
    length = 2 * math.pi * circ.radius
    return PathArrays(x=circ.radius * np.sin(th), y=sgn * circ.radius * (1.0 - np.cos(th)),
                      curvature=np.full(n, sgn / circ.radius), w=np.full(n, 3.0), ds=ds, closed=True,
                      length=length, bounds=np.zeros(0), sector_bounds=np.array([0.0, length]))


def grip_line(v: VehicleSpec) -> tuple[float, float, float, float]:
    """Peak friction coefficient as a line in tyre load, mu(Fz) = mu0 + mu1 Fz, longitudinal and
    lateral: the point-mass envelope the driver's speed plan uses."""
    t = v.tyre
    if isinstance(t, MagicFormulaTyreSpec):
        p, fz0 = t.load_sensitivity, t.nominal_load
        return (t.mu_x * t.tcc * (1 - p), t.mu_x * t.tcc * p / fz0, t.mu_y * t.tcc * (1 - p), t.mu_y * t.tcc * p / fz0)
    return (2.9405 * t.tcc, -0.0003 * t.tcc, 2.9405 * t.tcc, -0.0003 * t.tcc)


def initial_state(v: VehicleSpec, scene: SceneSpec) -> dict[str, object]:
    """State at t = 0: static ride, rolling at the initial speed in the lowest gear below upshift."""
    v0 = scene.manoeuvre.initial_speed
    R = v.tyre.loaded_radius
    omega = v0 / R
    pt = v.powertrain
    gear = 1
    for k, ratio in enumerate(pt.gear_ratios):
        gear = k + 1
        if omega * ratio * pt.final_drive * RPM < pt.upshift_rpm:
            break
    out: dict[str, object] = {}
    for name, kind in STATE_MEMBERS.items():
        out[name] = np.zeros(4) if kind == VEC4 else (0 if kind == I32 else 0.0)
    out.update(vx=v0, omega=np.full(4, omega), gear=gear, fuel=v.mass.fuel)
    if scene.track is not None:  # on the start line, pointing down the track
        g = scene.track.geometry()
        out.update(x=float(g.x[0]), y=float(g.y[0]), yaw=float(g.heading[0]))
    return out


def batch_rows(loaded: Sequence, slot_of) -> tuple[list[dict], list[dict], int]:
    """Runs that share a batch (``LoadedScene``s): each one's parameter row (vehicle and scene settings,
    ``trace_slot = slot_of(lane)``), its initial state, and the batch's step budget (the longest
    ``max_time``)."""
    prow, srow = [], []
    for lane, ls in enumerate(loaded):
        row = vehicle_params(ls.vehicle)
        row.update(scene_params(ls.scene))
        row["trace_slot"] = slot_of(lane)
        prow.append(row)
        srow.append(initial_state(ls.vehicle, ls.scene))
    max_steps = max(int(math.ceil(ls.scene.limits.max_time / ls.scene.dt)) + 2 for ls in loaded)
    return prow, srow, max_steps


def trace_length(max_steps: int, prow: Sequence[dict]) -> int:
    """Trace samples to allocate per traced run: every ``trace_every`` steps, the first and the last."""
    return max(int(math.ceil(max_steps / r["trace_every"])) + 3 for r in prow)


def stack(rows: Sequence[dict[str, object]], members: dict[str, object]) -> dict[str, np.ndarray]:
    """Stack per-vehicle dicts into (N,) / (N, k) arrays for ``from_numpy``."""
    out = {}
    for name, kind in members.items():
        arr = np.array([r[name] for r in rows])
        out[name] = arr.astype(np.int32) if kind == I32 else arr.astype(np.float64)
    return out


__all__ = [
    "Corners", "PathArrays", "corners", "vehicle_params", "scene_params",
    "sector_arrays", "road_arrays", "path_arrays", "grip_line", "initial_state", "batch_rows", "trace_length", "stack",
    "PARAM_MEMBERS",
]
