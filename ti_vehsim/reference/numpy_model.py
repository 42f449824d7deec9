"""The batch step in NumPy: the Taichi kernel written out with arrays over vehicles.

This module is the test oracle for the kernel (``tests/test_reference.py``: trajectories agree to
about 1e-9 in float64 over whole scenes) and the baseline of the benchmark (``ti_vehsim.bench``). It
is also the kernel's documentation in NumPy: every function below mirrors the ``ti.func`` of the same
name in ``ti_vehsim/model`` - same equations, same order of operations (so float64 results agree to
rounding), same parameters - and the driver loop mirrors ``Batch._k_reset`` / ``Batch._k_run``.

Layout: a per-vehicle scalar is an ``(N, 1)`` column and a per-wheel quantity an ``(N, 4)`` array
(wheel order FL, FR, RL, RR), so the two broadcast against each other like the kernel's scalars and
``vec4``s. The kernel's per-vehicle ``if``s become ``np.where`` (or :func:`_branch`, which evaluates
only the side some vehicle needs); its ``ti.static`` corner loops stay loops where they accumulate,
because the order of a floating-point sum is part of its result. Model switches (tyre model, road
profile, steering mode) are per vehicle, as in the kernel.

Inputs are exactly what the engine uploads: the per-vehicle dicts of
``ti_vehsim.engine.params.vehicle_params`` + ``scene_params`` stacked with ``params.stack``, the scene's
``sector_arrays`` / ``road_arrays`` / ``path_arrays`` and the stacked ``initial_state``. Precision is
float64 or float32 throughout (NumPy 2 keeps Python-float constants at the array's precision, like
Taichi's literals under ``default_fp``).

    >>> from ti_vehsim.reference.numpy_model import run_scene
    >>> res = run_scene("scenes/fs_accel_75m.yaml")        # mirrors simulate(...)
    >>> res.metrics["top_speed"], res.traces[0]["vx"]
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Mapping, Sequence

import numpy as np

from ..engine import params as P
from ..engine.types import (
    I32,
    METRIC_MEMBERS,
    PARAM_MEMBERS,
    SECTOR_MEMBERS,
    STATE_MEMBERS,
    TRACE_CHANNELS,
    VEC4,
    finish_metrics,
)
from ..model.common import (
    ATAN_MID_F32,
    ATAN_MID_F64,
    ATAN_MOREBITS,
    ATAN_P32,
    ATAN_P64,
    ATAN_Q64,
    ATAN_T3P8,
    COS_C,
    DEG,
    DIVERGED,
    INV_PI,
    LIFT_OFF,
    N_SIN_F32,
    N_SIN_F64,
    OFF_TRACK,
    OK,
    PI,
    RPM,
    RUNAWAY,
    RUNNING,
    SIN_C,
    SPUN,
    TIMEOUT,
    TO_DEG,
    V_LOW,
    G,
)
from ..model.driver import (
    EXIT_PATH,
    EXIT_SPEED_BELOW,
    EXIT_TIME,
    EXIT_X_ABOVE,
    EXIT_Y_ABOVE,
    EXIT_Y_BELOW,
    LIMIT_EXPONENTIAL,
    LIMIT_OFF,
    STEER_FIXED,
    STEER_LINE,
)
from ..model.road import N_BANDS
from ..model.tyre import THESIS_PEAK_LOAD

# ------------------------------------------------------------------------------------------------
# small helpers (model/common.py)
# ------------------------------------------------------------------------------------------------


def clamp(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def wrap_angle(a):
    """Wrap to (-pi, pi]."""
    return a - 2.0 * PI * np.floor((a + PI) / (2.0 * PI))


def atan(x):
    """The kernel's polynomial arctangent (model/common.py), same coefficients, same order."""
    a = np.abs(x)
    big = a > ATAN_T3P8
    if x.dtype == np.float64:
        mid = a > ATAN_MID_F64
        t = np.where(big, -1.0, np.where(mid, a - 1.0, a)) / np.where(big, a, np.where(mid, a + 1.0, 1.0))
        z = t * t
        pz = z * ATAN_P64[0]
        for k in range(1, 4):
            pz = (pz + ATAN_P64[k]) * z
        pz = pz + ATAN_P64[4]
        qz = z + ATAN_Q64[0]
        for k in range(1, 5):
            qz = qz * z + ATAN_Q64[k]
        more = np.where(big, ATAN_MOREBITS, np.where(mid, 0.5 * ATAN_MOREBITS, 0.0))
        y = np.where(big, 0.5 * PI, np.where(mid, 0.25 * PI, 0.0)) + ((t * (z * pz / qz) + t) + more)
    else:
        f = x.dtype.type
        mid = a > f(ATAN_MID_F32)
        t = np.where(big, f(-1.0), np.where(mid, a - f(1.0), a)) / np.where(big, a, np.where(mid, a + f(1.0), f(1.0)))
        z = t * t
        pz = z * f(ATAN_P32[0])
        for k in range(1, 4):
            pz = (pz + f(ATAN_P32[k])) * z
        y = np.where(big, f(0.5 * PI), np.where(mid, f(0.25 * PI), f(0.0))) + (pz * t + t)
    return np.where(x < 0.0, -y, y)


def atan2(y, x):
    r = atan(y / np.where(x == 0.0, 1.0, x))
    r = np.where(x == 0.0, np.where(y > 0.0, 0.5 * PI, np.where(y < 0.0, -0.5 * PI, 0.0)), r)
    return np.where(x < 0.0, r + np.where(y >= 0.0, PI, -PI), r)


def sincos(x):
    """The kernel's (sin x, cos x) (model/common.py)."""
    x = np.asarray(x)
    k = np.floor(x * INV_PI + 0.5)
    r = x - k * PI
    sign = 1.0 - 2.0 * (k - 2.0 * np.floor(0.5 * k))
    z = r * r
    n = N_SIN_F64 if x.dtype == np.float64 else N_SIN_F32
    ps = z * SIN_C[n] + SIN_C[n - 1]
    pc = z * COS_C[n] + COS_C[n - 1]
    for j in range(n - 2, -1, -1):
        ps = ps * z + SIN_C[j]
        pc = pc * z + COS_C[j]
    return sign * (r * ps), sign * pc


def sum4(a):
    """Sum over the wheels in the kernel's order ((a0 + a1) + a2) + a3 (``ti.Vector.sum``)."""
    return a[:, 0:1] + a[:, 1:2] + a[:, 2:3] + a[:, 3:4]


def max4(a):
    return np.max(a, axis=1, keepdims=True)


def min4(a):
    return np.min(a, axis=1, keepdims=True)


def _branch(mask, if_true, if_false):
    """Per-vehicle ``if``: evaluate only the side(s) some vehicle takes. ``mask`` is (N, 1); the
    callables return an array or a tuple of arrays."""
    if mask.all():
        return if_true()
    if not mask.any():
        return if_false()
    a, b = if_true(), if_false()
    if isinstance(a, tuple):
        return tuple(np.where(mask, x, y) for x, y in zip(a, b))
    return np.where(mask, a, b)


# ------------------------------------------------------------------------------------------------
# tyres (model/tyre.py)
# ------------------------------------------------------------------------------------------------


def slips(u, v, omega, radius):
    wr = omega * radius
    d = np.maximum(np.maximum(np.abs(wr), np.abs(u)), V_LOW)
    return (wr - u) / d, -v / d


def thesis_shape(alpha_deg, sliding_ratio):
    f = 0.25 * alpha_deg - 0.015625 * alpha_deg * alpha_deg
    return np.where(alpha_deg > 8.25, np.maximum(0.999 - 0.0181 * (alpha_deg - 8.25), sliding_ratio), f)


def thesis_peak(fz, tcc):
    f = np.minimum(fz, THESIS_PEAK_LOAD)
    return tcc * (2.9405 * f - 0.0003 * f * f)


def magic(x, b, c, d, e):
    bx = b * x
    return d * sincos(c * atan(bx - e * (bx - atan(bx))))[0]


def pure_forces(sigma, fz, p):
    alpha = atan(sigma)

    def thesis():
        f = thesis_peak(fz, p.tcc) * thesis_shape(alpha * TO_DEG, p.slide)
        return f, f

    def magic_formula():
        dfz = (fz - p.fz0) / p.fz0
        scale = np.maximum(1.0 + p.pload * dfz, 0.1) * fz * p.tcc
        fx0 = magic(sigma, p.b_x, p.c_x, p.mux * scale, p.e_x)
        fy0 = magic(alpha, p.b_y, p.c_y, p.muy * scale, p.e_y)
        return fx0, fy0

    fx0, fy0 = _branch(p.tyre_model == 0, thesis, magic_formula)
    return fx0, fy0, alpha


def tyre_forces(sx, sy, fz, p):
    se = np.maximum(np.sqrt(sx * sx + sy * sy), 1e-4)
    fx0, fy0, alpha = pure_forces(se, fz, p)
    return fx0 * sx / se, fy0 * sy / se, fx0 / se, alpha * TO_DEG


# ------------------------------------------------------------------------------------------------
# powertrain (model/powertrain.py)
# ------------------------------------------------------------------------------------------------


def _take(table, k):
    """table[i, k[i, j]] for each vehicle i (k an (N, m) integer array) -> (N, m)."""
    return table[np.arange(table.shape[0])[:, None], k]


def table_torque(p, rpm):
    """Linear interpolation in the (strictly increasing) table at rpm (N, m); the interval is the one the
    kernel's binary search finds: tq_rpm[k-1] <= rpm < tq_rpm[k] with k < n_tq."""
    n = p.n_tq
    last = _take(p.tq_val, n - 1)
    used = (np.arange(p.tq_rpm.shape[1]) < n)[:, None, :]
    k = np.sum((p.tq_rpm[:, None, :] <= rpm[:, :, None]) & used, axis=2)
    k = np.minimum(np.maximum(k, 1), n - 1)
    r0, r1 = _take(p.tq_rpm, k - 1), _take(p.tq_rpm, k)
    v0, v1 = _take(p.tq_val, k - 1), _take(p.tq_val, k)
    inner = v0 + (v1 - v0) * (rpm - r0) / (r1 - r0)
    tq = np.where(rpm > p.tq_rpm[:, 0:1], inner, p.tq_val[:, 0:1])
    return np.where(rpm >= _take(p.tq_rpm, n - 1), last, tq)


def gear_ratio(p, gear):
    k = np.minimum(np.maximum(gear - 1, 0), p.ratios.shape[1] - 1)
    g = _take(p.ratios, k)
    return np.where((gear >= 1) & (gear <= p.ratios.shape[1]), g, 0.0)


def wheel_rpm(p, omega):
    return (sum4(omega * p.driven) / p.n_driven) * RPM


def engine_torque(p, rpm_wheels, throttle, shifting):
    rpm = np.maximum(rpm_wheels, p.clutch_rpm)
    tq = table_torque(p, rpm) * throttle
    tq = np.where((rpm >= p.rev_limit) | shifting, 0.0, tq)
    return tq, rpm


def next_gear(p, gear, rpm_wheels):
    ratio = gear_ratio(p, gear)
    up = (rpm_wheels > p.upshift_rpm) & (gear < p.n_gears)
    down = (gear > 1) & (rpm_wheels * gear_ratio(p, gear - 1) / ratio < p.downshift_rpm)
    return np.where(up, gear + 1, np.where(down, gear - 1, gear))


# ------------------------------------------------------------------------------------------------
# road (model/road.py)
# ------------------------------------------------------------------------------------------------


def hash_unit(seed, side, k):
    """The kernel's counter-based hash -> [0, 1) (uint32 arithmetic wraps like the kernel's)."""
    h = seed.astype(np.uint32) * np.uint32(747796405) + np.asarray(side * 131 + k, np.uint32) * np.uint32(2891336453)
    h ^= h >> np.uint32(16)
    h *= np.uint32(2246822519)
    h ^= h >> np.uint32(13)
    h *= np.uint32(3266489917)
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32)  # exact: < 2**24; divided by 2**24 by the caller


def profile_height(x, seed, height, road, side, profile, time_input):
    """Height of one wheel track at x (N, 1) for the vehicles' profiles."""
    z = np.zeros_like(x)
    if (profile == 1).any():
        u = np.minimum(np.maximum((x - road.at) / road.ramp, 0.0), 1.0)
        z = np.where(profile == 1, height * u * u * (3.0 - 2.0 * u), z)
    if (profile == 2).any():
        w = np.where(time_input != 0, road.frequency, 1.0 / road.wavelength)
        sine = np.where(x >= road.at, height * sincos(2.0 * PI * w * (x - road.at))[0], 0.0)
        z = np.where(profile == 2, sine, z)
    if (profile == 3).any():
        k = np.arange(N_BANDS)
        phase = 2.0 * PI * (hash_unit(seed, side, k).astype(x.dtype) / 16777216.0)  # (N, bands)
        terms = road.band_amp * sincos(2.0 * PI * road.band_n * x + phase)[1]
        rough = np.add.accumulate(terms, axis=1)[:, -1:]  # sequential, as the kernel's += loop
        ramp = np.minimum(x / 2.0, 1.0)
        rough = rough * (ramp * ramp * (3.0 - 2.0 * ramp))
        z = np.where((profile == 3) & (x > 0.0), rough, z)
    return z


def road_heights(s, t, cx, seed, height, road, profile, time_input):
    """Road height under each wheel (N, 4)."""
    zr = np.zeros_like(cx)
    if (profile != 0).any():
        for w in range(4):
            side = 0 if w in (0, 2) else 1  # IS_LEFT
            x = np.where(time_input != 0, t, s + cx[:, w:w + 1])
            z = profile_height(x, seed, height, road, side, profile, time_input)
            zr[:, w:w + 1] = np.where(profile != 0, z * road.side_mask[w], 0.0)
    return zr


# ------------------------------------------------------------------------------------------------
# ride (model/vertical.py)
# ------------------------------------------------------------------------------------------------


def tyre_load(p, zu, vzu, zr, zr_dot):
    deflection = p.ft0 / p.kt + zr - zu
    f = p.ft0 + p.kt * (zr - zu) + p.ct * (zr_dot - vzu)
    contact = (deflection > 0.0) & (f > 0.0)
    return np.where(contact, f, 0.0), contact.astype(zu.dtype)


def _det3(m):
    """Taichi's 3x3 determinant (cofactor expansion down the first column); m: 3x3 lists of columns."""
    return (m[0][0] * (m[1][1] * m[2][2] - m[2][1] * m[1][2])
            - m[1][0] * (m[0][1] * m[2][2] - m[2][1] * m[0][2])
            + m[2][0] * (m[0][1] * m[1][2] - m[1][1] * m[0][2]))


def _inverse3(m):
    """Taichi's 3x3 inverse: inv[j][i] = (m[i+1][j+1] m[i+2][j+2] - m[i+2][j+1] m[i+1][j+2]) / det."""
    inv_det = 1.0 / _det3(m)
    e = lambda a, b: m[a % 3][b % 3]  # noqa: E731
    return [[inv_det * (e(i + 1, j + 1) * e(i + 2, j + 2) - e(i + 2, j + 1) * e(i + 1, j + 2)) for i in range(3)]
            for j in range(3)]


def _matvec3(m, v):
    return [m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3)]


def ride_step(p, s, contact, zr, zr_dot, f_body, m_sprung, dt):
    """Implicit-midpoint step of body (z, roll, pitch) and wheels; updates ``s`` in place. Body
    quantities are lists of three (N, 1) columns, wheel quantities (N, 4)."""
    qb = [s.z, s.roll, s.pitch]
    vb = [s.vz, s.roll_rate, s.pitch_rate]
    kg = -m_sprung * G * p.cg_h
    qb_mid = [qb[i] + 0.5 * dt * vb[i] for i in range(3)]
    rb = [f_body[0] - 0.0, f_body[1] - kg * qb_mid[1], f_body[2] - kg * qb_mid[2]]
    zero = np.zeros_like(m_sprung)
    S = [[m_sprung, zero, zero], [zero, p.ix + kg * dt * dt / 4.0, zero], [zero, zero, p.iy + kg * dt * dt / 4.0]]
    J = [np.ones_like(p.yc), p.yc, -p.xc]  # corner Jacobians (1, y_i, -x_i), (N, 4) each

    def dot_j(q):  # J_i . q for every corner, in the kernel's order
        return J[0] * q[0] + J[1] * q[1] + J[2] * q[2]

    zu_mid = s.zu + 0.5 * dt * s.vzu
    f_susp = p.ks * (zu_mid - dot_j(qb_mid)) + p.cs * (s.vzu - dot_j(vb))
    in_contact = contact > 0.5
    f_tyre = np.where(in_contact, p.kt * (zr - zu_mid) + p.ct * (zr_dot - s.vzu), -p.ft0)
    wt = np.where(in_contact, p.ct * dt / 2.0 + p.kt * dt * dt / 4.0, 0.0)
    ru = -f_susp + f_tyre
    wv = p.cs * dt / 2.0 + p.ks * dt * dt / 4.0
    a_uu = p.m_u + wv + wt
    Jw = [[J[i][:, w:w + 1] for i in range(3)] for w in range(4)]
    for w in range(4):  # the corners' sums accumulate in the kernel's static-loop order
        for i in range(3):
            rb[i] = rb[i] + f_susp[:, w:w + 1] * Jw[w][i]
    rb = [r * dt for r in rb]
    ru = ru * dt
    rhs = list(rb)
    coef = wv * (1.0 - wv / a_uu)
    load = wv * ru / a_uu
    for w in range(4):
        c, jw = coef[:, w:w + 1], Jw[w]
        for i in range(3):
            for j in range(3):
                S[i][j] = S[i][j] + c * (jw[i] * jw[j])
            rhs[i] = rhs[i] + load[:, w:w + 1] * jw[i]
    dvb = _matvec3(_inverse3(S), rhs)
    dvu = (ru + wv * dot_j(dvb)) / a_uu
    s.z, s.roll, s.pitch = [qb[i] + dt * (vb[i] + 0.5 * dvb[i]) for i in range(3)]
    s.vz, s.roll_rate, s.pitch_rate = [vb[i] + dvb[i] for i in range(3)]
    s.zu = s.zu + dt * (s.vzu + 0.5 * dvu)
    s.vzu = s.vzu + dvu


# ------------------------------------------------------------------------------------------------
# driver (model/driver.py)
# ------------------------------------------------------------------------------------------------


def slip_limit(target, slip_deg, model, max_slip_deg, aggression):
    active = (model != LIMIT_OFF) & (slip_deg > max_slip_deg) & (target > 0.0)
    out = target
    if active.any():
        expo = target * np.power(max_slip_deg / slip_deg, 0.02 * aggression)
        lin = target - 0.01 * aggression * (slip_deg - max_slip_deg)
        out = np.where(active, np.where(model == LIMIT_EXPONENTIAL, expo, lin), target)
    return clamp(out, 0.0, 1.0)


def path_point(path, k):
    """Path station(s) k (wrapped for a closed path, clamped for an open one)."""
    n = path.n
    if path.closed:
        i = np.mod(k, n)  # Taichi's % on integers is Python's (sign of the divisor)
    else:
        i = np.clip(k, 0, n - 1)
    return path.x[i], path.y[i]


_SEARCH = np.arange(-2, 9)


def path_track(path, idx, x, y):
    """Nearest station in idx-2 .. idx+8 (the first of equals, as the kernel's strict <), lateral offset."""
    cand = idx + _SEARCH
    px, py = path_point(path, cand)
    d = (px - x) ** 2 + (py - y) ** 2
    best = idx + _SEARCH[np.argmin(d, axis=1)][:, None]
    if not path.closed:
        best = np.clip(best, 0, path.n - 1)
    j0 = best
    if not path.closed:
        j0 = np.where(best >= path.n - 1, best - 1, best)
    p0x, p0y = path_point(path, j0)
    p1x, p1y = path_point(path, j0 + 1)
    tx, ty = p1x - p0x, p1y - p0y
    norm = np.maximum(np.sqrt(tx * tx + ty * ty), 1e-9)
    tnx, tny = tx / norm, ty / norm
    return best, tnx * (y - p0y) - tny * (x - p0x)


def pure_pursuit(path, idx, x, y, c_yaw, s_yaw, speed, wheelbase, preview_time, min_preview):
    lookahead = np.maximum(min_preview, preview_time * speed)
    steps = (lookahead / path.ds).astype(np.int32) + 1
    tx, ty = path_point(path, idx + steps)
    dx = tx - x
    dy = ty - y
    yb = -s_yaw * dx + c_yaw * dy
    l2 = np.maximum(dx * dx + dy * dy, 1e-6)
    return atan(2.0 * wheelbase * yb / l2)


def drift_angle(vx, vy, speed):
    return np.where(speed > 1.0, -atan2(vy, vx), 0.0)


def sector_targets(sec, p, s, path, drift, drift_rate, speed, t_in_sector, plan_speed, c_yaw, s_yaw):
    counter = np.where(sec.counter != 0, -drift - p.csag * drift_rate, 0.0)

    def line():
        lookahead = np.maximum(p.min_preview, p.preview_time * speed)
        dy = sec.y_target - s.y
        yb = -s_yaw * lookahead + c_yaw * dy
        return atan(2.0 * p.wheelbase * yb / (lookahead * lookahead + dy * dy)) - p.csag * drift_rate

    def fixed():
        steer = sec.steer + counter
        sgn = np.where(sec.steer >= 0.0, 1.0, -1.0)
        yaw = wrap_angle(s.yaw)
        held = (sec.yaw_limit > 0.0) & (sgn * yaw > sec.yaw_limit)
        return np.where(held, (sgn * sec.yaw_limit - yaw) - drift, steer)

    def follow_path():
        return pure_pursuit(path, s.path_idx, s.x, s.y, c_yaw, s_yaw, speed, p.wheelbase, p.preview_time,
                            p.min_preview) - p.csag * drift_rate

    mode = sec.steer_mode
    steer = _branch(mode == STEER_LINE, line, lambda: _branch(mode == STEER_FIXED, fixed, follow_path))
    hold = (sec.speed >= 0.0) | (sec.plan != 0)
    v_target = np.where(sec.plan != 0, plan_speed, sec.speed + sec.ramp * t_in_sector)
    u = p.speed_gain * (v_target - speed)
    throttle = np.where(hold, clamp(u, 0.0, 1.0), sec.throttle)
    brake = np.where(hold, clamp(-u, 0.0, 1.0), sec.brake)
    return steer, throttle, brake


def sector_exit_value(kind, s, speed, t_in_sector):
    v = s.distance
    v = np.where(kind == EXIT_X_ABOVE, s.x, v)
    v = np.where(kind == EXIT_Y_ABOVE, s.y, v)
    v = np.where(kind == EXIT_Y_BELOW, -s.y, v)
    v = np.where(kind == EXIT_SPEED_BELOW, -speed, v)
    v = np.where(kind == EXIT_TIME, t_in_sector, v)
    return np.where(kind == EXIT_PATH, s.path_s, v)


def rate_limit(current, target, max_angle, max_rate, dt):
    t = clamp(target, -max_angle, max_angle)
    step = max_rate * dt
    return current + clamp(t - current, -step, step)


# ------------------------------------------------------------------------------------------------
# the driver's speed plan (model/plan.py)
# ------------------------------------------------------------------------------------------------

V_CAP = 120.0


def engine_force_max(p, v):
    """Best tractive force over the gears at speed v (N, m): all gears at once, then the best."""
    ratio = p.ratios[:, None, :]  # (N, 1, gears)
    rpm = np.maximum(v[:, :, None] / p.radius[:, :, None] * ratio * RPM, p.clutch_rpm[:, :, None])
    n, m, g = rpm.shape
    tq = table_torque(p, rpm.reshape(n, m * g)).reshape(n, m, g)
    ok = (np.arange(g) < p.n_gears[:, :, None]) & (rpm < p.rev_limit[:, :, None])
    force = np.where(ok, tq * ratio * p.eff[:, :, None] / p.radius[:, :, None], 0.0)
    return np.maximum(np.max(force, axis=2), 0.0)  # max is exact in any order: the kernel's running max


def _normal_load(p, v2):
    m = p.m_dry + p.fuel0
    normal = m * G + (p.k_df_f + p.k_df_r) * v2
    return m, normal, normal / 4.0


def lateral_limit(p, v, ay):
    """The lateral force of ``envelope`` alone (the apex iteration needs nothing else; in the kernel
    the unused drive and brake limits are dead code)."""
    m, normal, fz = _normal_load(p, v * v)
    track = 0.5 * ((p.yc[:, 0:1] - p.yc[:, 1:2]) + (p.yc[:, 2:3] - p.yc[:, 3:4]))
    dfz = np.minimum(0.5 * m * np.abs(ay) * p.cg_h / track, fz)  # per axle, each side
    return p.plan_margin * np.maximum(p.grip[:, 2:3] * normal + p.grip[:, 3:4] * (4.0 * fz * fz + 4.0 * dfz * dfz),
                                      0.05 * normal)


def envelope(p, v, ay):
    """Point-mass limits at speed v and lateral acceleration ay: lateral, drive and braking force."""
    v2 = v * v
    _m, normal, fz = _normal_load(p, v2)
    mux = np.maximum(p.grip[:, 0:1] + p.grip[:, 1:2] * fz, 0.05)
    fx = p.plan_margin * mux * normal
    traction = p.plan_margin * mux * (p.w_driven + p.k_df_driven * v2)
    return (lateral_limit(p, v, ay), np.minimum(engine_force_max(p, v), traction),
            np.minimum(fx, sum4(p.tb) / p.radius))


def friction_left(p, v, kappa, fy_max):
    m = p.m_dry + p.fuel0
    u = m * v * v * np.abs(kappa) / np.maximum(fy_max, 1e-6)
    return np.sqrt(np.maximum(1.0 - u * u, 0.0))


def plan_lanes(p, path):
    """Every vehicle's speed plan along the path (N, n) and the plan's lap (or run) time (N, 1)."""
    n, ds, closed = path.n, path.ds, path.closed
    m = p.m_dry + p.fuel0
    rows = np.arange(len(m))[:, None]
    kap = np.abs(path.curvature)[None, :]
    plan = np.full((len(m), n), V_CAP, dtype=m.dtype)
    for _ in range(24):  # apex speeds by damped fixed-point iteration, all stations at once
        fy = lateral_limit(p, plan, plan * plan * kap)
        plan = np.where(kap > 1e-5, 0.5 * plan + 0.5 * np.minimum(np.sqrt(fy / (m * kap)), V_CAP), plan)
    k_min = np.argmin(plan, axis=1)[:, None]  # the first of the slowest (the kernel's strict <)
    start = k_min if closed else np.zeros_like(k_min)
    steps = n if closed else n - 1
    v = plan[rows, start]
    if not closed:
        v = np.minimum(p.v0, v)
        plan[:, 0:1] = v
    for j in range(steps):  # forward: accelerate out of every corner
        k = (start + j) % n
        k1 = (k + 1) % n
        fy, drive, _b = envelope(p, v, v * v * path.curvature[k])
        a = (drive * friction_left(p, v, path.curvature[k], fy) - p.k_drag * v * v) / m
        v = np.minimum(np.sqrt(np.maximum(v * v + 2.0 * a * ds, 0.0)), plan[rows, k1])
        plan[rows, k1] = v
    start_b = k_min if closed else np.full_like(k_min, n - 1)
    v = plan[rows, start_b]
    for j in range(steps):  # backward: brake into every corner
        k = (start_b - j + n) % n
        k0 = (k - 1 + n) % n
        fy, _d, brake = envelope(p, v, v * v * path.curvature[k])
        a = (brake * friction_left(p, v, path.curvature[k], fy) + p.k_drag * v * v) / m
        v = np.minimum(np.sqrt(v * v + 2.0 * a * ds), plan[rows, k0])
        plan[rows, k0] = v
    ks = np.arange(steps)
    terms = 2.0 * ds / np.maximum(plan[:, ks] + plan[:, (ks + 1) % n], 1e-3)
    return plan, np.add.accumulate(terms, axis=1)[:, -1:]  # sequential sum, as the kernel's +=


# ------------------------------------------------------------------------------------------------
# one step (model/step.py)
# ------------------------------------------------------------------------------------------------


def wheel_spin(p, omega, u_w, u_new, kx, fx_w, t_drive, t_friction, inertia, dt):
    """New wheel speeds: the slip velocity sl = omega R - u integrated linearly implicitly in the tyre's
    secant stiffness, relative to the ground's change u_new - u; brakes and bearing as Coulomb friction
    that can stop a wheel but never drive it backwards."""
    R = p.radius
    d = np.maximum(np.maximum(np.abs(omega * R), np.abs(u_w)), V_LOW)
    eps = dt * R * R * kx / (d * inertia)
    f_free = R * (t_drive - R * fx_w) / inertia
    dsl_fric = dt * R * t_friction / inertia
    sl = omega * R - u_w
    du = u_new - u_w
    # rolling wheel: friction opposes its spin; it stops rather than reverse
    sgn = np.where(omega > 0.0, 1.0, -1.0)
    rolling = (u_new + sl + (dt * f_free - sgn * dsl_fric - du) / (1.0 + eps)) / R
    rolling = np.where(rolling * sgn <= 0.0, 0.0, rolling)
    # stopped wheel: it starts to turn only once the free torque beats the friction
    w_free = (u_new + sl + (dt * f_free - du) / (1.0 + eps)) / R
    hold = dsl_fric / R
    stopped = np.where(np.abs(w_free) > hold, w_free - hold * np.where(w_free > 0.0, 1.0, -1.0), 0.0)
    return np.where(omega != 0.0, rolling, stopped)


def plan_speed_at(path, plan, lane, idx, speed, preview_time, min_preview):
    """This vehicle's planned speed one preview ahead (never less than ``min_preview`` metres)."""
    steps = (np.maximum(speed * preview_time, min_preview) / path.ds).astype(np.int32)
    k = idx + steps
    k = np.mod(k, path.n) if path.closed else np.minimum(k, path.n - 1)
    return plan[lane, k]


def step_lane(p, s, scene):
    """Advance every vehicle of ``s`` by one step (in place). Returns the tyre contact flags."""
    path, road = scene.path, scene.road
    dt = p.dt
    real = s.vx.dtype
    hold = p.hold_still != 0
    speed = np.sqrt(s.vx * s.vx + s.vy * s.vy)

    # --- road and tyre loads
    zr = road_heights(s.distance, s.t, p.xc, p.seed, p.road_height, road, p.road_profile, p.road_time)
    zr_dot = (zr - s.zr_prev) / dt
    fz, contact = tyre_load(p, s.zu, s.vzu, zr, zr_dot)

    # --- wheel kinematics: contact-patch velocity in each wheel's frame
    zero = np.zeros_like(s.steer)
    steer_w = np.concatenate([s.steer, s.steer, zero, zero], axis=1)
    sn_w, cs_w = sincos(steer_w)
    s_yaw, c_yaw = sincos(s.yaw)
    u_b = s.vx - s.yaw_rate * p.yc
    v_b = s.vy + s.yaw_rate * p.xc
    u_w = u_b * cs_w + v_b * sn_w
    v_w = -u_b * sn_w + v_b * cs_w
    sx, sy = slips(u_w, v_w, s.omega, p.radius)
    fx_w, fy_w, kx, slip_eq_deg = tyre_forces(sx, sy, fz, p)
    fx_w = np.where(hold, fx_w * 0.0, fx_w)
    fy_w = np.where(hold, fy_w * 0.0, fy_w)

    # --- driver
    sec = SimpleNamespace(**{k: v[s.sector] for k, v in vars(scene.sectors).items()})
    t_in = s.t - s.t_sector
    exit_prev = sector_exit_value(sec.exit_kind, s, speed, t_in)
    drift = s.drift
    course_rate = (s.vx * s.ay - s.vy * s.ax) / np.maximum(speed * speed, 1.0)
    raw_rate = np.where(speed <= 1.0, 0.0, s.yaw_rate - course_rate)
    s.drift_rate = s.drift_rate + (raw_rate - s.drift_rate) * dt / (p.reaction_time + dt)
    drift_rate = s.drift_rate
    v_plan = np.zeros_like(speed)
    if (p.has_path != 0).any():
        v_plan = np.where(p.has_path != 0, plan_speed_at(path, scene.plan, p.lane, s.path_idx, speed, p.preview_time,
                                                                 p.min_preview), 0.0)
    steer_t, throttle_t, brake_t = sector_targets(sec, p, s, path, drift, drift_rate, speed, t_in, v_plan,
                                                  c_yaw, s_yaw)
    steer = rate_limit(s.steer, steer_t, p.max_steer, p.steer_rate, dt)
    tc_slip = max4(slip_eq_deg * p.driven)
    abs_slip = max4(slip_eq_deg)
    throttle = slip_limit(throttle_t, tc_slip, p.tc_model, p.tc_slip, p.tc_aggr)
    brake = slip_limit(brake_t, abs_slip, p.abs_model, p.abs_slip, p.abs_aggr)
    throttle = np.where(hold, 0.0, throttle)
    brake = np.where(hold, 1.0, brake)
    steer = np.where(hold, 0.0, steer)

    # --- powertrain and brakes
    rpm_w = wheel_rpm(p, s.omega) * gear_ratio(p, s.gear)
    shifting = s.shift_timer > 0.0
    t_eng, rpm = engine_torque(p, rpm_w, throttle, shifting)
    ratio = gear_ratio(p, s.gear)
    t_drive = p.driven * (t_eng * ratio * p.eff / p.n_driven)
    inertia = p.iw + np.zeros_like(p.driven)
    inertia = np.where(rpm_w >= p.clutch_rpm, inertia + p.driven * (p.i_engine * ratio * ratio / p.n_driven), inertia)
    t_friction = brake * p.tb + p.t_bear

    # --- aero
    u_air = s.vx
    drag = p.k_drag * u_air * np.abs(u_air)
    df_f = p.k_df_f * u_air * u_air
    df_r = p.k_df_r * u_air * u_air

    # --- planar chassis (semi-implicit Euler)
    fx_b = fx_w * cs_w - fy_w * sn_w
    fy_b = fx_w * sn_w + fy_w * cs_w
    mass = p.m_dry + s.fuel
    fx_tot = sum4(fx_b) - drag
    fy_tot = sum4(fy_b)
    mz = sum4(p.xc * fy_b - p.yc * fx_b)
    ax = fx_tot / mass
    ay = fy_tot / mass
    moving = ~hold
    vx = s.vx + dt * (ax + s.yaw_rate * s.vy)
    vy = s.vy + dt * (ay - s.yaw_rate * vx)
    yaw_rate = s.yaw_rate + dt * mz / p.iz
    x = s.x + dt * (vx * c_yaw - vy * s_yaw)
    y = s.y + dt * (vx * s_yaw + vy * c_yaw)
    yaw = s.yaw + dt * yaw_rate
    distance = s.distance + dt * np.sqrt(vx * vx + vy * vy)
    for name, new in (("vx", vx), ("vy", vy), ("yaw_rate", yaw_rate), ("x", x), ("y", y), ("yaw", yaw),
                      ("distance", distance)):
        setattr(s, name, np.where(moving, new, getattr(s, name)))

    # --- wheel spin (after the chassis: relative to the ground's motion)
    steer_n = np.concatenate([steer, steer, zero, zero], axis=1)
    s_n, c_n = sincos(steer_n)
    u_new = (s.vx - s.yaw_rate * p.yc) * c_n + (s.vy + s.yaw_rate * p.xc) * s_n
    omega = wheel_spin(p, s.omega, u_w, u_new, kx, fx_w, t_drive, t_friction, inertia, dt)
    omega = np.where(hold, s.omega * 0.0, omega)

    # --- ride
    m_sprung = p.m_s + s.fuel
    share = m_sprung / mass
    f_lx = share * fx_tot + drag
    f_ly = share * fy_tot
    a = p.xc[:, 0:1]
    b = -p.xc[:, 2:3]
    f_body = [-(df_f + df_r) + (p.fuel0 - s.fuel) * G, p.cg_h * f_ly, -p.cg_h * f_lx + a * df_f - b * df_r]
    ride_step(p, s, contact, zr, zr_dot, f_body, m_sprung, dt)

    # --- bookkeeping
    s.spin = s.spin + dt * omega
    s.omega = omega
    s.zr_prev = zr
    s.steer = steer
    s.shift_timer = np.maximum(s.shift_timer - dt, 0.0)
    gear = next_gear(p, s.gear, rpm_w)
    shift = ~shifting & (gear != s.gear)
    s.gear = np.where(shift, gear, s.gear)
    s.shift_timer = np.where(shift, p.shift_time, s.shift_timer)
    s.fuel = np.maximum(s.fuel - p.fuel_rate * np.maximum(t_eng, 0.0) * rpm / RPM * dt, 0.0)
    s.t = s.t + dt
    s.throttle, s.brake, s.rpm, s.ax, s.ay = throttle, brake, rpm, ax, ay
    s.fz, s.fx, s.fy, s.slip_ratio = fz, fx_w, fy_w, sx
    s.slip_tan = -v_w / np.maximum(np.abs(u_w), V_LOW)
    s.zr = zr
    s.drift = drift_angle(s.vx, s.vy, np.sqrt(s.vx * s.vx + s.vy * s.vy))

    # --- path tracking and the sector program
    if (p.has_path != 0).any():
        idx, lateral = path_track(path, s.path_idx, s.x, s.y)
        laps = s.laps
        if path.closed:
            laps = np.where(idx >= path.n, laps + 1, np.where(idx < 0, laps - 1, laps))
            idx = np.where(idx >= path.n, idx - path.n, np.where(idx < 0, idx + path.n, idx))
        on = p.has_path != 0
        s.path_idx = np.where(on, idx, s.path_idx)
        s.laps = np.where(on, laps, s.laps)
        path_s_prev = s.path_s
        s.path_s = np.where(on, path.ds * s.path_idx.astype(real) + path.length * s.laps.astype(real), s.path_s)
        s.lateral_error = np.where(on, lateral, s.lateral_error)
        if path.n_bounds:  # timing line crossed: split time, inside the step
            pending = on & (s.next_split < path.n_bounds)
            b = path.bounds[np.minimum(s.next_split, path.n_bounds - 1)]
            hit = pending & (s.path_s >= b)
            if hit.any():
                frac = clamp((b - path_s_prev) / np.maximum(s.path_s - path_s_prev, 1e-9), 0.0, 1.0)
                rows = np.nonzero(hit[:, 0])[0]
                scene.splits[p.lane[rows, 0], s.next_split[rows, 0]] = (s.t - dt + frac * dt)[rows, 0]
                s.next_split = np.where(hit, s.next_split + 1, s.next_split)
    new_speed = np.sqrt(s.vx * s.vx + s.vy * s.vy)
    exit_now = sector_exit_value(sec.exit_kind, s, new_speed, s.t - s.t_sector)
    crossed = exit_now > sec.exit_value
    if crossed.any():
        frac = clamp((sec.exit_value - exit_prev) / np.maximum(exit_now - exit_prev, 1e-12), 0.0, 1.0)
        t_cross = s.t - dt + frac * dt
        last = s.sector + 1 >= p.n_sectors
        done, advance = crossed & last, crossed & ~last
        s.status = np.where(done, OK, s.status)
        s.status_time = np.where(done, t_cross, s.status_time)
        s.sector = np.where(advance, s.sector + 1, s.sector)
        s.t_sector = np.where(advance, t_cross, s.t_sector)
    return contact


def check_status(p, s, contact, path):
    """Flag vehicles whose state has left the physical (mirrors model.step.check_status)."""
    finite = np.ones(s.vx.shape, dtype=bool)
    for v in (s.vx, s.vy, s.yaw_rate, s.z, s.roll, s.pitch, s.x, s.y):
        finite &= np.abs(v) < 1e20  # NaN compares false
    finite &= np.all((np.abs(s.omega) < 1e20) & (np.abs(s.zu) < 1e20), axis=1, keepdims=True)
    speed = np.sqrt(s.vx * s.vx + s.vy * s.vy)
    s.lift_timer = np.where(contact > 0.5, 0.0, s.lift_timer + p.dt)
    runaway = ((speed > p.max_speed) | (np.abs(s.yaw_rate) > p.max_yaw_rate) | (np.abs(s.roll) > 0.5)
               | (np.abs(s.pitch) > 0.5) | (np.abs(s.z) > 0.5))
    spun = (speed > 3.0) & (np.abs(s.drift) > p.spin_limit)
    st = s.status
    # the kernel's if / elif chain, last branch first
    st = np.where((st == RUNNING) & (s.t >= p.max_time), TIMEOUT, st)
    st = np.where(spun, SPUN, st)
    st = np.where(max4(s.lift_timer) > p.lift_time, LIFT_OFF, st)
    st = np.where(runaway, RUNAWAY, st)
    st = np.where(~finite, DIVERGED, st)
    if (p.has_path != 0).any():
        off = (np.abs(s.lateral_error) > 0.5 * path.w[s.path_idx] + p.off_track_margin)
        st = np.where((p.has_path != 0) & (st == RUNNING) & off, OFF_TRACK, st)
    changed = st != s.status
    s.status = st
    s.status_time = np.where(changed, s.t, s.status_time)


def update_metrics(p, s, m, path):
    speed = np.sqrt(s.vx * s.vx + s.vy * s.vy)
    m.distance = s.distance
    m.top_speed = np.maximum(m.top_speed, speed)
    m.max_lateral_accel = np.maximum(m.max_lateral_accel, np.abs(s.ay))
    m.max_longitudinal_accel = np.maximum(m.max_longitudinal_accel, s.ax)
    m.max_braking_decel = np.maximum(m.max_braking_decel, -s.ax)
    m.min_wheel_load = np.minimum(m.min_wheel_load, min4(s.fz))
    m.max_wheel_load = np.maximum(m.max_wheel_load, max4(s.fz))
    m.max_roll = np.maximum(m.max_roll, np.abs(s.roll))
    m.max_pitch = np.maximum(m.max_pitch, np.abs(s.pitch))
    m.max_slip_angle = np.maximum(m.max_slip_angle, max4(np.abs(s.slip_tan)))  # |tan|, as the kernel
    m.max_slip_ratio = np.maximum(m.max_slip_ratio, max4(np.abs(s.slip_ratio)))
    m.max_drift = np.maximum(m.max_drift, np.abs(s.drift))
    m.final_speed = speed
    m.min_speed = np.where(s.distance > 10.0, np.minimum(m.min_speed, speed), m.min_speed)
    m.sim_time = s.t
    m.fuel_used = p.fuel0 - s.fuel
    if (p.has_path != 0).any():
        on = p.has_path != 0
        m.max_lateral_error = np.where(on, np.maximum(m.max_lateral_error, np.abs(s.lateral_error)),
                                       m.max_lateral_error)
        off = on & (np.abs(s.lateral_error) > 0.5 * path.w[s.path_idx])
        m.time_off_track = np.where(off, m.time_off_track + p.dt, m.time_off_track)
    # understeer regression (ISO 4138) between 0.1 and 0.5 g
    ay = np.abs(s.ay)
    use = (speed > 2.0) & (ay > 0.1 * G) & (ay < 0.5 * G)
    if use.any():
        xk = ay / G
        yk = (s.steer - p.wheelbase * s.yaw_rate / speed) * np.where(s.ay >= 0.0, 1.0, -1.0) / DEG
        m.us_n = np.where(use, m.us_n + 1.0, m.us_n)
        m.us_sx = np.where(use, m.us_sx + xk, m.us_sx)
        m.us_sy = np.where(use, m.us_sy + yk, m.us_sy)
        m.us_sxx = np.where(use, m.us_sxx + xk * xk, m.us_sxx)
        m.us_sxy = np.where(use, m.us_sxy + xk * yk, m.us_sxy)


def trace_frame(s):
    """(N, 64) trace rows in ``TRACE_CHANNELS`` order (mirrors engine.batch._trace_frame)."""
    scal = [s.t, s.x, s.y, s.yaw, s.z, s.vz, s.roll, s.roll_rate, s.pitch, s.pitch_rate, s.vx, s.vy,
            np.sqrt(s.vx * s.vx + s.vy * s.vy), s.yaw_rate, s.ax, s.ay, s.steer, s.throttle, s.brake,
            s.gear * 1.0, s.rpm, s.distance, s.lateral_error, s.fuel]
    wheel = [s.fz, s.fx, s.fy, s.omega, s.spin, s.zu, s.vzu, s.zr, atan(s.slip_tan), s.slip_ratio]
    return np.concatenate([np.asarray(a, np.float64) for a in scal + wheel], axis=1)


# ------------------------------------------------------------------------------------------------
# the batch: upload, reset, run (engine/batch.py)
# ------------------------------------------------------------------------------------------------


def _columns(stacked: Mapping[str, np.ndarray], members: Mapping[str, object], real, n: int) -> SimpleNamespace:
    """Stacked (N,) / (N, k) arrays -> (N, 1) / (N, k) columns at the working precision."""
    out = {}
    for name, kind in members.items():
        a = np.asarray(stacked[name])
        a = a.reshape(n, -1) if a.ndim > 1 else a.reshape(n, 1)
        out[name] = a.astype(np.int32 if kind == I32 else real).copy()
    return SimpleNamespace(**out)


def _scene(sectors: Mapping, road: Mapping, path: P.PathArrays, real) -> SimpleNamespace:
    sec = {k: np.asarray(sectors[k]).astype(np.int32 if SECTOR_MEMBERS[k] == I32 else real) for k in SECTOR_MEMBERS}
    rd = SimpleNamespace(at=real(road["at"]), frequency=real(road["frequency"]), wavelength=real(road["wavelength"]),
                         ramp=real(road["ramp"]), band_amp=np.asarray(road["band_amp"], real),
                         band_n=np.asarray(road["band_n"], real),
                         side_mask=[real(v) for v in np.asarray(road["side_mask"])])
    bounds = np.asarray(path.bounds, real)[:P.MAX_SPLITS]
    pth = SimpleNamespace(x=np.asarray(path.x, real), y=np.asarray(path.y, real),
                          curvature=np.asarray(path.curvature, real), w=np.asarray(path.w, real), n=int(len(path.x)),
                          ds=real(path.ds), length=real(path.length), closed=bool(path.closed), bounds=bounds,
                          n_bounds=len(bounds))
    return SimpleNamespace(sectors=SimpleNamespace(**sec), road=rd, path=pth)


class NumpyBatch:
    """Vehicles sharing one scene program, stepped together (the NumPy twin of ``engine.batch.Batch``)."""

    def __init__(self, params: Mapping[str, np.ndarray], state: Mapping[str, np.ndarray], sectors: Mapping,
                 road: Mapping, path: P.PathArrays, fp: str = "f64", n_trace: int = 0) -> None:
        if fp not in ("f32", "f64"):
            raise ValueError(f"fp must be f32 or f64, got {fp!r}")
        self.real = np.float32 if fp == "f32" else np.float64
        n = len(np.asarray(params["dt"]))
        self.n = n
        self.p = _columns(params, PARAM_MEMBERS, self.real, n)
        self.s = _columns(state, STATE_MEMBERS, self.real, n)
        self.m = SimpleNamespace(**{k: np.zeros((n, 1), self.real) for k in METRIC_MEMBERS})
        self.m.min_wheel_load[:] = 1e30
        self.m.min_speed[:] = 1e30
        self.p.lane = np.arange(n)[:, None]  # a vehicle's row in the per-vehicle plan and split arrays
        self.scene = _scene(sectors, road, path, self.real)
        self.scene.plan = np.zeros((n, self.scene.path.n), self.real)
        self.scene.splits = np.zeros((n, P.MAX_SPLITS))
        slots = self.p.trace_slot[:, 0]
        n_slots = int(slots.max()) + 1 if (slots >= 0).any() else 0
        self.traces = np.zeros((n_slots, n_trace, len(TRACE_CHANNELS)))
        self._reset()

    def _reset(self) -> None:
        p, s = self.p, self.s
        run = s.status == RUNNING
        zr = road_heights(s.distance, s.t, p.xc, p.seed, p.road_height, self.scene.road, p.road_profile, p.road_time)
        s.zr_prev = np.where(run, zr, s.zr_prev)
        s.zr = np.where(run, zr, s.zr)
        s.fz = np.where(run, p.ft0, s.fz)
        s.drift = np.where(run, drift_angle(s.vx, s.vy, np.sqrt(s.vx * s.vx + s.vy * s.vy)), s.drift)
        s.n_trace = np.where(run, 0, s.n_trace).astype(np.int32)
        if (run & (p.has_path != 0)).any():  # each vehicle's speed plan (model/plan.py)
            # vehicles with identical parameters have identical plans: plan each distinct one once
            keys = np.concatenate([v.reshape(self.n, -1).astype(np.float64) for k, v in vars(p).items()
                                   if k not in ("lane", "trace_slot")], axis=1)
            _u, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
            distinct = SimpleNamespace(**{k: v[first] for k, v in vars(p).items()})
            with np.errstate(all="ignore"):
                plan, t_plan = plan_lanes(distinct, self.scene.path)
            plan, t_plan = plan[inverse.ravel()], t_plan[inverse.ravel()]
            use = run & (p.has_path != 0)
            self.scene.plan[use[:, 0]] = plan[use[:, 0]]
            self.m.plan_lap_time = np.where(use, t_plan, self.m.plan_lap_time)
        self._record(p, s, run & (p.trace_slot >= 0))

    def _record(self, p, s, mask) -> None:
        """Append a trace row for each vehicle of the view (p, s) selected by ``mask`` (N, 1)."""
        rows = np.nonzero(mask[:, 0])[0]
        if not len(rows):
            return
        slot, k = p.trace_slot[rows, 0], s.n_trace[rows, 0]
        ok = k < self.traces.shape[1]
        frame = trace_frame(SimpleNamespace(**{name: v[rows] for name, v in vars(s).items()}))
        self.traces[slot[ok], k[ok]] = frame[ok]
        s.n_trace[rows] += 1

    def run(self, max_steps: int) -> int:
        """Step until every vehicle has stopped or ``max_steps`` steps were taken. Returns steps taken."""
        lanes, p_view = None, None
        done = 0
        with np.errstate(all="ignore"):
            while done < max_steps:
                running = np.nonzero(self.s.status[:, 0] == RUNNING)[0]
                if not len(running):
                    break
                full = len(running) == self.n
                if full:
                    p, s, m = self.p, self.s, self.m
                else:  # step only the running vehicles (the kernel's ``break``)
                    if lanes is None or not np.array_equal(lanes, running):
                        lanes = running
                        p_view = SimpleNamespace(**{k: v[lanes] for k, v in vars(self.p).items()})
                    p = p_view
                    s = SimpleNamespace(**{k: v[lanes] for k, v in vars(self.s).items()})
                    m = SimpleNamespace(**{k: v[lanes] for k, v in vars(self.m).items()})
                contact = step_lane(p, s, self.scene)
                check_status(p, s, contact, self.scene.path)
                update_metrics(p, s, m, self.scene.path)
                s.step = s.step + 1
                rec = (p.trace_slot >= 0) & ((s.step % p.trace_every == 0) | (s.status != RUNNING))
                if rec.any():
                    self._record(p, s, rec)
                if not full:
                    for k, v in vars(s).items():
                        getattr(self.s, k)[lanes] = v
                    for k, v in vars(m).items():
                        getattr(self.m, k)[lanes] = v
                done += 1
        return done

    def results(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
        """(metrics, state, traces, splits) shaped like ``engine.batch.Batch.download``, float64."""
        def flat(ns, kinds):
            out = {}
            for k, v in vars(ns).items():
                a = v[:, 0] if v.shape[1] == 1 and kinds.get(k) != VEC4 else v
                out[k] = a.astype(np.int64) if a.dtype == np.int32 else a.astype(np.float64)
            return out
        return finish_metrics(flat(self.m, {})), flat(self.s, STATE_MEMBERS), self.traces, self.scene.splits.copy()


# ------------------------------------------------------------------------------------------------
# scenes end to end (mirrors simulate._run_group, host side)
# ------------------------------------------------------------------------------------------------


@dataclass
class SceneResult:
    metrics: dict[str, np.ndarray]
    state: dict[str, np.ndarray]
    traces: list  # one DataFrame-like dict of channel -> array per vehicle
    steps: int
    splits: np.ndarray  # (N, MAX_SPLITS) split times at the path's timing boundaries


def build_batch(loaded: Sequence[Any], fp: str = "f64", traced: bool = True) -> tuple[NumpyBatch, int]:
    """A NumpyBatch for already-loaded scenes sharing one scene program, and its step budget."""
    first = loaded[0]
    path = P.path_arrays(first.scene)
    prow, srow, max_steps = P.batch_rows(loaded, lambda lane: lane if traced else -1)
    n_trace = P.trace_length(max_steps, prow) if traced else 0
    batch = NumpyBatch(P.stack(prow, PARAM_MEMBERS), P.stack(srow, STATE_MEMBERS), P.sector_arrays(first.scene, path),
                       P.road_arrays(first.scene), path, fp=fp, n_trace=n_trace)
    return batch, max_steps


def run_scene(scene, overrides: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
              fp: str = "f64") -> SceneResult:
    """Run a scene file (once per override set, one batch) and return metrics, final state and traces."""
    from ..config.load import load_scene

    sets = [overrides] if isinstance(overrides, Mapping) else list(overrides or [{}])
    loaded = [load_scene(scene, o) for o in sets]
    batch, max_steps = build_batch(loaded, fp)
    steps = batch.run(max_steps)
    metrics, state, traces, splits = batch.results()
    out = []
    for lane in range(batch.n):
        k = int(state["n_trace"][lane])
        out.append({c: traces[lane, :k, j] for j, c in enumerate(TRACE_CHANNELS)})
    return SceneResult(metrics, state, out, steps, splits)


__all__ = ["NumpyBatch", "SceneResult", "build_batch", "run_scene", "step_lane", "check_status", "update_metrics"]
