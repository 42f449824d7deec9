"""Quasi-steady-state speed plan (lap-time pre-pass in the style of OpenLAP / OptimumLap).

The vehicle is reduced to an :class:`EnvelopeVehicle`: a point mass with four quasi-static
wheel loads (static + aero + longitudinal and lateral load transfer), each tyre's peak forces
as a function of its load, a friction ellipse per axle, a powertrain force curve and a brake
limit. From it follows the g-g-speed envelope ``ax_min(v, ay) <= ax <= ax_max(v, ay)``, and the
steady cornering limit ``ay_max(v)``.

:func:`speed_plan` then gives the target speed at every station of a
:class:`~ti_vehsim.track.geometry.TrackGeometry`:

1. apex speeds: the largest v at which steady cornering (ax = 0, drag balanced by the driven
   tyres) on the local curvature is possible (bisection, exact to ~1e-10 relative);
2. a forward pass (full acceleration, Heun step in v^2 that never uses more than the envelope
   at the start of the step) and a backward pass (full braking, the same with the envelope at
   the end of the step), each capped by the apex speeds;
3. v = min(forward, backward). On a closed track both passes start at the slowest apex and are
   repeated until the lap is periodic; an open track starts at ``v_start`` (0 = standing start,
   None = the geometry's ``standing_start`` flag, else the apex speed at s = 0) and ends free
   (or at ``v_end``).

Guarantee (checked after the passes against the exact envelope, with a correction loop): on every
interval [s_i, s_{i+1}] the constant acceleration ``ax[i] = (v_{i+1}^2 - v_i^2) / (2 ds)``
satisfies ``ax[i] <= ax_max(v_i, ay_i)`` when accelerating and ``ax[i] >= ax_min(v_{i+1},
ay_{i+1})`` when braking, and ``v_i <= v_apex_i`` (so ``|ay_i| <= ay_max(v_i)``) everywhere.

Load model and assumptions (documented for the README):
- longitudinal load transfer ``m ax h / L`` (all inertial; drag is taken to act at ground level);
- lateral load transfer per axle ``share * m ay h / track`` with the front share
  ``roll_share_front`` (default ``track_front / (track_front + track_rear)``, which makes the
  per-side transfer equal on both axles); an unloaded inner wheel is clamped at 0 N;
- lateral force split between axles by steady yaw balance: ``Fy_f = m ay b / L``;
- camber (optional): each wheel's inclination, a function of speed and lateral acceleration, scales
  its peak lateral force and adds a thrust that the axle's lateral share need not take from its
  ellipse;
- traction: driven axle(s) (``all`` = ideal split) within their ellipse, and ``drive_force(v)``;
- braking: all four tyres with ideal distribution (or a fixed ``brake_bias_front``) and
  ``brake_force_max``; drag ``k_drag v^2`` and rolling resistance help braking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import numpy as np

from .geometry import TrackGeometry

__all__ = [
    "EnvelopeVehicle",
    "SpeedPlan",
    "BrakingZone",
    "Corner",
    "speed_plan",
    "constant_mu_tyre",
    "power_limited_drive",
]

_FP_ITERS = 30
_FP_TOL = 1e-10


def constant_mu_tyre(mu_x: float, mu_y: Optional[float] = None):
    """A tyre whose peak forces are proportional to load: ``(mu_x fz, mu_y fz)``."""
    mu_y = mu_x if mu_y is None else mu_y

    def peak_force(fz):
        fz = np.maximum(np.asarray(fz, float), 0.0)
        return mu_x * fz, mu_y * fz

    return peak_force


def power_limited_drive(force_max: float, power: float, v_max: float = np.inf):
    """``min(force_max, power / v)``, zero above ``v_max`` (a simple powertrain curve)."""

    def drive_force(v):
        v = np.asarray(v, float)
        f = np.minimum(force_max, power / np.maximum(v, 1e-9))
        return np.where(v > v_max, 0.0, f)

    return drive_force


@dataclass(frozen=True)
class EnvelopeVehicle:
    """Parameters of the quasi-steady-state envelope (SI units).

    peak_force(fz) -> (fx_max, fy_max): one tyre's peak forces at vertical load fz (N),
    vectorised over any array shape. drive_force(v) -> max tractive force at the contact
    patches (N) at speed v (m/s), vectorised, defined at v = 0.
    k_df_front / k_df_rear: downforce at each axle, N per (m/s)^2; k_drag: N per (m/s)^2.
    """

    mass: float
    cg_to_front_axle: float
    wheelbase: float
    cg_height: float
    track_front: float
    track_rear: float
    peak_force: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    drive_force: Callable[[np.ndarray], np.ndarray]
    driven_axle: str = "rear"
    brake_force_max: float = math.inf
    g: float = 9.81
    k_df_front: float = 0.0
    k_df_rear: float = 0.0
    k_drag: float = 0.0
    roll_share_front: Optional[float] = None
    rolling_resistance: float = 0.0
    brake_bias_front: Optional[float] = None
    v_max: float = 120.0
    traction_mass: float = 0.0  # equivalent mass the driven tyres also accelerate (undriven wheels' I / R^2)
    steered_front: bool = False  # front tyres steered by atan(L kappa): their lateral force / cos, and its scrub
    # camber(v, |ay|) -> inclination of the outer-front, inner-front, outer-rear, inner-rear wheels to the
    # road, top leaning into the turn + (rad); each scales its peak lateral force by 1 - p gamma^2 and
    # adds a thrust k fz gamma into the turn (k = camber_stiffness, p = camber_grip_loss)
    camber: Optional[Callable[[np.ndarray, np.ndarray], tuple]] = None
    camber_stiffness: float = 0.0
    camber_grip_loss: float = 0.0

    def __post_init__(self) -> None:
        def pos(name):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")

        for k in ("mass", "wheelbase", "track_front", "track_rear", "g", "v_max"):
            pos(k)
        if not (0 < self.cg_to_front_axle < self.wheelbase):
            raise ValueError(
                f"cg_to_front_axle {self.cg_to_front_axle} must lie inside the wheelbase "
                f"(0, {self.wheelbase})"
            )
        for k in ("cg_height", "k_df_front", "k_df_rear", "k_drag", "rolling_resistance"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be finite and >= 0, got {v!r}")
        if self.driven_axle not in ("rear", "front", "all"):
            raise ValueError(f"driven_axle must be 'rear', 'front' or 'all', got {self.driven_axle!r}")
        if not (self.brake_force_max > 0):
            raise ValueError(f"brake_force_max must be > 0 (inf = tyre-limited), got {self.brake_force_max}")
        if self.roll_share_front is not None and not (0 <= self.roll_share_front <= 1):
            raise ValueError(f"roll_share_front must be in [0, 1], got {self.roll_share_front}")
        if self.brake_bias_front is not None and not (0 < self.brake_bias_front < 1):
            raise ValueError(f"brake_bias_front must be in (0, 1), got {self.brake_bias_front}")

    # ------------------------------------------------------------------ loads
    @property
    def b(self) -> float:
        """CG to rear axle (m)."""
        return self.wheelbase - self.cg_to_front_axle

    @property
    def share_front(self) -> float:
        if self.roll_share_front is not None:
            return float(self.roll_share_front)
        return self.track_front / (self.track_front + self.track_rear)

    def axle_loads(self, v, ax):
        """(front, rear) axle vertical loads (N) with aero and longitudinal transfer."""
        v = np.asarray(v, float)
        ax = np.asarray(ax, float)
        m, L = self.mass, self.wheelbase
        dlong = m * ax * self.cg_height / L
        ff = m * self.g * self.b / L + self.k_df_front * v * v - dlong
        fr = m * self.g * self.cg_to_front_axle / L + self.k_df_rear * v * v + dlong
        return np.maximum(ff, 0.0), np.maximum(fr, 0.0)

    def wheel_loads(self, v, ax, ay) -> np.ndarray:
        """Quasi-static loads FL, FR, RL, RR (N), stacked on a new first axis.
        ay > 0 (left turn) loads the right wheels."""
        ay = np.asarray(ay, float)
        (fo, fi), (ro, ri) = self._side_loads(v, ax, np.abs(ay))
        left = ay >= 0
        fl = np.where(left, fi, fo)
        fr = np.where(left, fo, fi)
        rl = np.where(left, ri, ro)
        rr = np.where(left, ro, ri)
        return np.stack(np.broadcast_arrays(fl, fr, rl, rr))

    def _side_loads(self, v, ax, ay_abs):
        ff, fr = self.axle_loads(v, ax)
        m, h = self.mass, self.cg_height
        lam = self.share_front
        dlat_f = lam * m * ay_abs * h / self.track_front
        dlat_r = (1.0 - lam) * m * ay_abs * h / self.track_rear
        fi = np.maximum(0.5 * ff - dlat_f, 0.0)
        ri = np.maximum(0.5 * fr - dlat_r, 0.0)
        return (ff - fi, fi), (fr - ri, ri)

    def _capacity(self, v, ax, ay_abs):
        """Axle peak forces (FXf, FYf, FXr, FYr) at the quasi-static loads, and each axle's camber
        thrust into the turn (Tf, Tr; 0 without ``camber``)."""
        (fo, fi), (ro, ri) = self._side_loads(v, ax, ay_abs)
        fz = np.stack(np.broadcast_arrays(fo, fi, ro, ri))
        fx, fy = self.peak_force(fz)
        fx = np.broadcast_to(np.asarray(fx, float), fz.shape)
        fy = np.broadcast_to(np.asarray(fy, float), fz.shape)
        thrust = np.zeros(fz.shape)
        if self.camber is not None:
            lean = self.camber(np.asarray(v, float), np.asarray(ay_abs, float))
            gamma = np.stack(np.broadcast_arrays(*lean, fo)[:4])
            fy = fy * (1.0 - self.camber_grip_loss * gamma ** 2)
            thrust = self.camber_stiffness * fz * gamma
        return (fx[0] + fx[1], fy[0] + fy[1], fx[2] + fx[3], fy[2] + fy[3],
                thrust[0] + thrust[1], thrust[2] + thrust[3])

    def _limits(self, v, ay_abs, ax):
        """(lat_ok, traction force, brake force, resistance) at loads for (v, ax, ay)."""
        v = np.asarray(v, float)
        m, L = self.mass, self.wheelbase
        FXf, FYf, FXr, FYr, Tf, Tr = self._capacity(v, ax, ay_abs)
        fyf = m * ay_abs * self.b / L
        fyr = m * ay_abs * self.cg_to_front_axle / L
        scrub = 0.0
        if self.steered_front:  # steer of a steady turn, atan(L kappa) with kappa = ay / v^2
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.where(v > 1e-6, L * ay_abs / np.maximum(v * v, 1e-12), 0.0)
            fyf = fyf * np.sqrt(1.0 + x * x)
            scrub = fyf * x / np.sqrt(1.0 + x * x)
        with np.errstate(divide="ignore", invalid="ignore"):  # the slip forces take what the thrust does not
            uf = np.where(fyf != Tf, np.abs(fyf - Tf) / FYf, 0.0)
            ur = np.where(fyr != Tr, np.abs(fyr - Tr) / FYr, 0.0)
        uf = np.nan_to_num(uf, nan=np.inf)
        ur = np.nan_to_num(ur, nan=np.inf)
        lat_ok = (uf <= 1.0) & (ur <= 1.0)
        rxf = FXf * np.sqrt(np.clip(1.0 - uf * uf, 0.0, 1.0))
        rxr = FXr * np.sqrt(np.clip(1.0 - ur * ur, 0.0, 1.0))
        if self.driven_axle == "rear":
            tyre_t = rxr
        elif self.driven_axle == "front":
            tyre_t = rxf
        else:
            tyre_t = rxf + rxr
        drive = np.asarray(self.drive_force(v), float)
        df = (self.k_df_front + self.k_df_rear) * v * v
        resist = self.k_drag * v * v + self.rolling_resistance * (m * self.g + df) + scrub
        # the tyres' traction also spins up the undriven wheels: as the force that gives the same ax on m
        tyre_eq = resist + m * (tyre_t - resist) / (m + self.traction_mass)
        f_trac = np.minimum(np.maximum(drive, 0.0), tyre_eq)
        if self.brake_bias_front is None:
            tyre_b = rxf + rxr
        else:
            beta = self.brake_bias_front
            tyre_b = np.minimum(rxf / beta, rxr / (1.0 - beta))
        f_brake = np.minimum(self.brake_force_max, tyre_b)
        return lat_ok, f_trac, f_brake, resist

    # --------------------------------------------------------------- envelope
    def _solve_ax(self, v, ay, braking: bool) -> np.ndarray:
        """Self-consistent limit ax at (v, |ay|): fixed-point iteration on the load transfer,
        with bisection on the feasibility condition where the iteration does not converge
        (a 2-cycle can appear at the lateral limit, where one axle saturates)."""
        v, ay = np.broadcast_arrays(np.asarray(v, float), np.abs(np.asarray(ay, float)))
        m = self.mass

        def f(ax):
            _, ft, fb, res = self._limits(v_, ay_, ax)
            return -(fb + res) / m if braking else (ft - res) / m

        v_, ay_ = v, ay
        ax = np.zeros(v.shape)
        prev = ax
        conv = np.zeros(v.shape, bool)
        for _ in range(_FP_ITERS):
            new = f(ax)
            conv = np.abs(new - ax) < _FP_TOL
            prev, ax = ax, new
            if conv.all():
                break
        out = np.maximum(prev, ax) if braking else np.minimum(prev, ax)
        if conv.all():
            return out
        # bisection on the elements that cycle: keep the feasible end connected to ax = 0
        idx = np.nonzero(~conv)
        v_, ay_ = v[idx], ay[idx]

        def feasible(ax):
            lat_ok, ft, fb, res = self._limits(v_, ay_, ax)
            if braking:
                return lat_ok & (ax >= -(fb + res) / m)
            return lat_ok & (ax <= (ft - res) / m)

        zero = np.zeros(v_.shape)
        ok0 = feasible(zero)
        span = 2.0 * np.maximum(np.abs(prev[idx]), np.abs(ax[idx])) + 1.0
        far = -span if braking else span
        lo, hi = zero, far  # lo feasible, hi infeasible (as far as we know)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            ok = feasible(mid)
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        res_sel = np.where(ok0, lo, out[idx])
        out = np.array(out)
        out[idx] = res_sel
        return out

    def ax_max(self, v, ay) -> np.ndarray:
        """Largest longitudinal acceleration (m/s^2) at speed v with lateral acceleration ay
        (full throttle; may be < 0 above the top speed or beyond the lateral limit)."""
        return self._solve_ax(v, ay, braking=False)

    def ax_min(self, v, ay) -> np.ndarray:
        """Most negative longitudinal acceleration (m/s^2, <= 0): full braking at (v, ay)."""
        return self._solve_ax(v, ay, braking=True)

    def steady_ok(self, v, ay) -> np.ndarray:
        """Whether steady cornering (ax = 0) at (v, ay) is possible: both axles within their
        lateral limit and the driven tyres/powertrain able to balance drag."""
        v, ay = np.broadcast_arrays(np.asarray(v, float), np.abs(np.asarray(ay, float)))
        lat_ok, ft, _, res = self._limits(v, ay, np.zeros(v.shape))
        return lat_ok & (ft >= res)

    def ay_max(self, v) -> np.ndarray:
        """Steady cornering limit |ay| (m/s^2) at speed v (bisection)."""
        v = np.asarray(v, float)
        lo = np.zeros(v.shape)
        ok0 = self.steady_ok(v, lo)
        hi = np.full(v.shape, 2.0 * self.g)
        for _ in range(12):
            more = self.steady_ok(v, hi)
            if not np.any(more & ok0):
                break
            hi = np.where(more, 2.0 * hi, hi)
        lo = np.where(self.steady_ok(v, hi), hi, lo)  # feasible at the cap (extreme aero)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            ok = self.steady_ok(v, mid)
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
            if np.max(hi - lo, initial=0.0) < 1e-12 * max(1.0, float(np.max(hi, initial=1.0))):
                break
        return np.where(ok0, lo, 0.0)

    def apex_speed(self, curvature, n_grid: int = 121) -> np.ndarray:
        """Largest speed (m/s) at which steady cornering on ``curvature`` (1/m) is possible,
        capped at ``v_max`` (the first limit found scanning up from rest)."""
        k = np.abs(np.asarray(curvature, float))
        shape = k.shape
        k = k.ravel()
        vg = np.linspace(0.0, self.v_max, n_grid)
        V = vg[None, :]
        ok = self.steady_ok(V, V * V * k[:, None])  # (n, grid)
        if not np.all(ok[:, 0]):
            raise ValueError("the vehicle cannot sustain any speed (drive force below resistance at rest)")
        bad = ~ok
        first_bad = np.where(bad.any(axis=1), bad.argmax(axis=1), n_grid)
        out = np.full(k.size, self.v_max)
        idx = np.nonzero(first_bad < n_grid)[0]
        if idx.size:
            lo = vg[first_bad[idx] - 1]
            hi = vg[first_bad[idx]]
            kk = k[idx]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                okm = self.steady_ok(mid, mid * mid * kk)
                lo = np.where(okm, mid, lo)
                hi = np.where(okm, hi, mid)
                if np.max(hi - lo) < 1e-10:
                    break
            out[idx] = lo
        return out.reshape(shape)

    def ggv(self, v, n_ay: int = 41) -> dict[str, np.ndarray]:
        """The g-g-speed envelope on a grid: for each speed v[i], ``ay[i, j]`` from
        -ay_max to +ay_max and ``ax_max[i, j]``, ``ax_min[i, j]`` (m/s^2)."""
        v = np.asarray(v, float).ravel()
        aym = self.ay_max(v)
        frac = np.linspace(-1.0, 1.0, n_ay)
        ay = aym[:, None] * frac[None, :]
        V = np.broadcast_to(v[:, None], ay.shape)
        return {"v": v, "ay_max": aym, "ay": ay,
                "ax_max": self.ax_max(V, ay), "ax_min": self.ax_min(V, ay)}


# ============================================================================ plan
@dataclass(frozen=True)
class BrakingZone:
    s_start: float  # braking point (m)
    s_end: float  # end of braking = corner entry at its apex speed (m); < s_start if it wraps
    v_start: float  # speed at the braking point (m/s)
    v_end: float  # speed at the end of braking (m/s)
    i_start: int
    i_end: int
    min_ax: float  # strongest deceleration in the zone (m/s^2, < 0)
    distance: float  # braking distance (m)


@dataclass(frozen=True)
class Corner:
    s_start: float  # first station where the speed is at the lateral (apex) limit (m)
    s_end: float
    s_min: float  # station of the lowest speed (m)
    v_min: float  # minimum corner speed (m/s)
    radius_min: float  # tightest radius in the corner (m)


@dataclass(frozen=True, eq=False)
class SpeedPlan:
    """Result of :func:`speed_plan`. Station arrays (length ``track.n``):

    s, v (m/s), ay = v^2 * curvature, ax[i] = constant acceleration on [s_i, s_{i+1}]
    (the last station of an open track repeats the last interval), v_apex, v_forward,
    v_backward, t (time at each station from s = 0).
    """

    track: TrackGeometry
    s: np.ndarray
    v: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    curvature: np.ndarray
    v_apex: np.ndarray
    v_forward: np.ndarray
    v_backward: np.ndarray
    t: np.ndarray
    lap_time: float
    sector_bounds: np.ndarray
    sector_times: np.ndarray
    braking_zones: tuple[BrakingZone, ...]
    corners: tuple[Corner, ...]
    g: float = 9.81
    timed_sectors: tuple[int, ...] = field(default=())

    @property
    def min_corner_speeds(self) -> np.ndarray:
        return np.array([c.v_min for c in self.corners])

    @property
    def max_lateral_g(self) -> float:
        return float(np.max(np.abs(self.ay)) / self.g)

    @property
    def timed_time(self) -> Optional[float]:
        """Mean time of the track's timed sectors (skidpad: the rules' score), else None."""
        if not self.timed_sectors:
            return None
        return float(np.mean(self.sector_times[list(self.timed_sectors)]))

    @property
    def interval_ax(self) -> np.ndarray:
        """Acceleration on each interval (n - 1 for an open track, n for a closed one)."""
        return self.ax[: self._n_int]

    @property
    def _n_int(self) -> int:
        return self.s.size if self.track.closed else self.s.size - 1

    def time_at(self, s) -> np.ndarray:
        """Elapsed time (s) at distance s from the start (constant acceleration per interval)."""
        s = np.asarray(s, float)
        ds = self.track.ds
        n_int = self._n_int
        i = np.clip(np.floor(s / ds).astype(int), 0, n_int - 1)
        x = np.clip(s - i * ds, 0.0, ds)
        v0 = self.v[i]
        a = self.ax[i]
        vx = np.sqrt(np.maximum(v0 * v0 + 2.0 * a * x, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = np.where(x > 0, 2.0 * x / (v0 + vx), 0.0)
        return self.t[i] + dt

    def speed_at(self, s) -> np.ndarray:
        """Target speed at distance s (exact within the constant-acceleration interval)."""
        s = self.track.wrap_s(s)
        ds = self.track.ds
        i = np.clip(np.floor(s / ds).astype(int), 0, self._n_int - 1)
        x = np.clip(s - i * ds, 0.0, ds)
        return np.sqrt(np.maximum(self.v[i] ** 2 + 2.0 * self.ax[i] * x, 0.0))

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Float64 station arrays for upload to (Taichi) fields: v, ax, ay, t."""
        return {"v": np.array(self.v), "ax": np.array(self.ax), "ay": np.array(self.ay),
                "t": np.array(self.t)}


def _resample(track: TrackGeometry, ds: float) -> TrackGeometry:
    from dataclasses import replace

    L = track.length
    if track.closed:
        n = max(int(round(L / ds)), 4)
        s = np.arange(n) * (L / n)
    else:
        n = max(int(round(L / ds)), 1)
        s = np.arange(n + 1) * (L / n)
    smp = track.sample(s)
    return replace(track, s=s, ds=L / n, _tree=None,
                   **{k: smp[k] for k in ("x", "y", "heading", "curvature", "width_left", "width_right")})


class _Table:
    """Per-station envelope tabulated on a uniform speed grid from 0 to that station's apex
    speed (fast scalar lookup). ``rows[row_of[i]]`` is station i's row; ``offset[i]`` lowers
    it (envelope repair)."""

    def __init__(self, rows: np.ndarray, row_of: np.ndarray, v_top: np.ndarray):
        self.rows = [list(map(float, r)) for r in rows]
        self.row_of = [int(k) for k in row_of]
        self.n = rows.shape[1]
        self.inv_dv = [(self.n - 1) / max(float(vt), 1e-12) for vt in v_top]
        self.offset = np.zeros(len(row_of))

    def reorder(self, order: np.ndarray) -> None:
        self.row_of = [self.row_of[int(k)] for k in order]

    def __call__(self, i: int, v: float) -> float:
        r = self.row_of[i]
        row = self.rows[r]
        x = v * self.inv_dv[r]
        k = int(x)
        if k >= self.n - 1:
            return row[-1] - self.offset[i]
        f = x - k
        return row[k] * (1.0 - f) + row[k + 1] * f - self.offset[i]


def _forward(A: _Table, apex: np.ndarray, ds: float, v0: float, n_int: int, n: int) -> np.ndarray:
    out = np.empty(n_int + 1)
    v = min(v0, apex[0])
    out[0] = v
    two_ds = 2.0 * ds
    for i in range(n_int):
        j = (i + 1) % n
        a0 = max(A(i % n, v), 0.0) if v <= apex[i % n] else A(i % n, v)
        vp = min(math.sqrt(max(v * v + two_ds * a0, 0.0)), apex[j])
        a1 = max(A(j, vp), 0.0)
        a = min(a0, 0.5 * (a0 + a1))
        v = min(math.sqrt(max(v * v + two_ds * a, 0.0)), apex[j])
        out[i + 1] = v
    return out


def _backward(D: _Table, apex: np.ndarray, ds: float, v_last: float, n_int: int, n: int) -> np.ndarray:
    out = np.empty(n_int + 1)
    v = min(v_last, apex[n_int % n])
    out[n_int] = v
    two_ds = 2.0 * ds
    for i in range(n_int - 1, -1, -1):
        j = (i + 1) % n
        d0 = max(D(j, v), 0.0)
        vp = min(math.sqrt(v * v + two_ds * d0), apex[i])
        d1 = max(D(i, vp), 0.0)
        d = min(d0, 0.5 * (d0 + d1))
        v = min(math.sqrt(v * v + two_ds * d), apex[i])
        out[i] = v
    return out


def speed_plan(
    track: Union[TrackGeometry, "object"],
    vehicle: EnvelopeVehicle,
    v_start: Optional[float] = None,
    ds: Optional[float] = None,
    v_end: Optional[float] = None,
    n_grid: int = 121,
) -> SpeedPlan:
    """Quasi-steady-state speed plan of ``vehicle`` on ``track``.

    track: a TrackGeometry or a TrackSpec (its geometry at ``ds`` is used).
    v_start: open tracks only: speed at s = 0 (0 = standing start); None uses 0 if the track has
        ``standing_start`` and the apex speed at s = 0 otherwise (flying start).
    ds: station spacing (m); None keeps the geometry's own.
    v_end: open tracks only: speed cap at the end (None = free).
    """
    if not isinstance(track, TrackGeometry):
        geo_fn = getattr(track, "geometry", None)
        if geo_fn is None:
            raise TypeError("track must be a TrackGeometry or a TrackSpec")
        track = geo_fn(ds) if ds is not None else geo_fn()
    elif ds is not None and abs(ds - track.ds) > 1e-9 * max(1.0, ds):
        track = _resample(track, ds)
    geo = track
    n = geo.n
    dsa = geo.ds
    kappa = np.asarray(geo.curvature, float)
    closed = geo.closed
    n_int = n if closed else n - 1
    if n_int < 1:
        raise ValueError("the track needs at least two stations")

    k_unique, first, row_of = np.unique(np.abs(kappa), return_index=True, return_inverse=True)
    v_top = vehicle.apex_speed(k_unique)
    apex = v_top[row_of]
    VV = v_top[:, None] * np.linspace(0.0, 1.0, n_grid)[None, :]
    AY = VV * VV * k_unique[:, None]
    # below the apex speed full throttle never decelerates (steady cornering is feasible)
    A = _Table(np.maximum(vehicle.ax_max(VV, AY), 0.0), row_of, v_top)
    D = _Table(np.maximum(-vehicle.ax_min(VV, AY), 0.0), row_of, v_top)

    if closed:
        k0 = int(np.argmin(apex))
        order = np.r_[np.arange(k0, n), np.arange(0, k0)]
    else:
        order = np.arange(n)
        if v_start is None:
            v_start = 0.0 if geo.standing_start else float(apex[0])
        if not (v_start >= 0 and math.isfinite(v_start)):
            raise ValueError(f"v_start must be >= 0 m/s, got {v_start}")
    ap = apex[order]
    # tables are indexed by rotated station number
    A.reorder(order)
    D.reorder(order)

    ev = vehicle
    for _repair in range(40):  # the envelope can jump (clutch engagement, a gear change): a few more rounds
        if closed:
            v0 = ap[0]
            for _ in range(20):
                vf = _forward(A, ap, dsa, v0, n_int, n)
                if vf[-1] >= v0 - 1e-12:
                    break
                v0 = vf[-1]
            vb_end = ap[0]
            for _ in range(20):
                vb = _backward(D, ap, dsa, vb_end, n_int, n)
                if vb[0] >= vb_end - 1e-12:
                    break
                vb_end = vb[0]
            # periodic seam: station 0 value is the same both ways
            vf0 = min(vf[0], vf[-1])
            vb0 = min(vb[0], vb[-1])
            vf[0] = vf[-1] = vf0
            vb[0] = vb[-1] = vb0
        else:
            vf = _forward(A, ap, dsa, float(v_start), n_int, n)
            vend = ap[-1] if v_end is None else min(float(v_end), ap[-1])
            vb = _backward(D, ap, dsa, vend, n_int, n)
        v = np.minimum(vf, vb)
        # exact envelope check on every interval
        v0s, v1s = v[:-1], v[1:]
        a = (v1s**2 - v0s**2) / (2.0 * dsa)
        idx0 = np.arange(n_int) % n
        idx1 = (np.arange(n_int) + 1) % n
        k_rot = kappa[order]
        ay0 = v0s**2 * k_rot[idx0]
        ay1 = v1s**2 * k_rot[idx1]
        acc = a > 0
        brk = a < 0
        axp = ev.ax_max(v0s, ay0)
        axn = ev.ax_min(v1s, ay1)
        tol = 1e-6  # m/s^2: the load-transfer fixed point is exact to about this; far below any effect
        over = np.where(acc, a - axp, -np.inf)
        under = np.where(brk, axn - a, -np.inf)
        bad_f = over > tol
        bad_b = under > tol
        if not (np.any(bad_f) or np.any(bad_b)):
            break
        # shift the tabulated envelope at the offending stations by the excess and redo
        np.add.at(A.offset, idx0[bad_f], over[bad_f] + 1e-9)
        np.add.at(D.offset, idx1[bad_b], under[bad_b] + 1e-9)
    else:  # pragma: no cover - safety net
        raise RuntimeError("speed plan did not converge to the vehicle envelope")

    # undo the rotation
    inv = np.empty(n, int)
    inv[order] = np.arange(n)
    if closed:
        v_st, vf_st, vb_st = v[:n][inv], vf[:n][inv], vb[:n][inv]
        # interval accelerations in original station order (interval i: i -> i+1 mod n)
        vn = np.roll(v_st, -1)
        ax = (vn**2 - v_st**2) / (2.0 * dsa)
    else:
        v_st, vf_st, vb_st = v, vf, vb
        ax_int = (v_st[1:] ** 2 - v_st[:-1] ** 2) / (2.0 * dsa)
        ax = np.append(ax_int, ax_int[-1])
    ay = v_st**2 * kappa

    # times
    vi = v_st
    vj = np.roll(v_st, -1) if closed else v_st[1:]
    vi_int = vi[:n_int]
    ssum = vi_int + vj[:n_int]
    if np.any(ssum <= 0):
        raise ValueError("the speed plan stops on the track (zero speed at consecutive stations)")
    dt = 2.0 * dsa / ssum
    t_full = np.concatenate([[0.0], np.cumsum(dt)])
    lap_time = float(t_full[-1])
    t_st = t_full[:n]

    bounds = geo.sector_bounds
    plan = SpeedPlan(
        track=geo, s=np.array(geo.s), v=v_st, ax=ax, ay=ay, curvature=kappa, v_apex=apex,
        v_forward=vf_st, v_backward=vb_st, t=t_st, lap_time=lap_time,
        sector_bounds=bounds, sector_times=np.zeros(bounds.size - 1),
        braking_zones=(), corners=(), g=vehicle.g, timed_sectors=tuple(geo.timed_sectors),
    )
    tb = np.append(plan.time_at(bounds[:-1]), lap_time)
    object.__setattr__(plan, "sector_times", np.diff(tb))
    object.__setattr__(plan, "braking_zones", _braking_zones(plan, n_int))
    object.__setattr__(plan, "corners", _corners(plan))
    return plan


def _runs(mask: np.ndarray, closed: bool) -> list[tuple[int, int]]:
    """Inclusive index runs [i, j] where mask is True (merged across the seam if closed)."""
    m = np.asarray(mask, bool)
    if not m.any():
        return []
    if m.all():
        return [(0, m.size - 1)]
    d = np.diff(np.r_[0, m.astype(int), 0])
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    runs = list(zip(starts.tolist(), ends.tolist()))
    if closed and len(runs) > 1 and runs[0][0] == 0 and runs[-1][1] == m.size - 1:
        first = runs.pop(0)
        last = runs.pop()
        runs.append((last[0], first[1]))  # wraps: start > end
    return runs


def _braking_zones(plan: SpeedPlan, n_int: int) -> tuple[BrakingZone, ...]:
    n = plan.s.size
    a = plan.ax[:n_int]
    vb, vf = plan.v_backward, plan.v_forward
    i = np.arange(n_int)
    brake = (a < -1e-9) & (vb[i] < vf[i] - 1e-9)
    zones = []
    for i0, i1 in _runs(brake, plan.track.closed):
        e = (i1 + 1) % n  # station at the end of the last braking interval
        if i0 <= i1:
            sel = a[i0: i1 + 1]
            dist = (e - i0 if e > i0 else n - i0 + e) * plan.track.ds
        else:
            sel = np.r_[a[i0:], a[: i1 + 1]]
            dist = ((n - i0) + e) * plan.track.ds
        zones.append(BrakingZone(
            s_start=float(plan.s[i0]), s_end=float(plan.s[e]),
            v_start=float(plan.v[i0]), v_end=float(plan.v[e]), i_start=int(i0), i_end=int(e),
            min_ax=float(sel.min()), distance=float(dist),
        ))
    return tuple(zones)


def _corners(plan: SpeedPlan, k_min: float = 1e-3) -> tuple[Corner, ...]:
    at_lim = (plan.v >= plan.v_apex * (1.0 - 1e-9)) & (np.abs(plan.curvature) > k_min)
    out = []
    for i0, i1 in _runs(at_lim, plan.track.closed):
        idx = np.arange(i0, i1 + 1) if i0 <= i1 else np.r_[np.arange(i0, plan.s.size), np.arange(0, i1 + 1)]
        j = idx[np.argmin(plan.v[idx])]
        out.append(Corner(
            s_start=float(plan.s[i0]), s_end=float(plan.s[i1]), s_min=float(plan.s[j]),
            v_min=float(plan.v[j]), radius_min=float(1.0 / np.max(np.abs(plan.curvature[idx]))),
        ))
    return tuple(out)
