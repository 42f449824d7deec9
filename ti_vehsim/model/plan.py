"""The driver's speed plan: a quasi-steady-state point-mass pass over the path, per vehicle.

Apex speeds from the lateral grip at each station (tyre friction falling linearly with load, aero
downforce adding load), then a forward pass limited by the engine (best gear at each speed), the
driven axle's grip and drag, and a backward pass limited by grip, brakes and drag, with the friction
circle shared between lateral and longitudinal demand. Closed paths start both passes at the slowest
apex, so the plan is periodic. ``plan_margin`` keeps the driver inside the tyres' limit. (The library's
4-wheel envelope in ``ti_vehsim.track.speedplan`` is the reference this point-mass plan is tested
against.)
"""

import taichi as ti

from .common import RPM, G
from .powertrain import table_torque

V_CAP = 120.0


@ti.func
def engine_force_max(p: ti.template(), v):
    """Best tractive force over the gears at speed v (engine at or above its slipper-clutch speed)."""
    best = 0.0
    for k in range(p.n_gears):  # a runtime loop: unrolled, its table look-ups made the kernel slow to load
        ratio = p.ratios[k]
        rpm = ti.max(v / p.radius * ratio * RPM, p.clutch_rpm)
        if rpm < p.rev_limit:
            best = ti.max(best, table_torque(p, rpm) * ratio * p.eff / p.radius)
    return best


@ti.func
def envelope(p: ti.template(), v, ay):
    """Point-mass limits at speed v and lateral acceleration ay: lateral force, drive force and braking
    force available [N]. Lateral load transfer (m ay h / track, half on each axle) costs grip on
    load-sensitive tyres: sum of (mu0 + mu1 Fz_i) Fz_i over the four wheels."""
    v2 = v * v
    m = p.m_dry + p.fuel0
    normal = m * G + (p.k_df_f + p.k_df_r) * v2
    fz = normal / 4.0
    track = 0.5 * ((p.yc[0] - p.yc[1]) + (p.yc[2] - p.yc[3]))
    dfz = ti.min(0.5 * m * ti.abs(ay) * p.cg_h / track, fz)  # per axle, each side
    mux = ti.max(p.grip[0] + p.grip[1] * fz, 0.05)
    fy = p.plan_margin * ti.max(p.grip[2] * normal + p.grip[3] * (4.0 * fz * fz + 4.0 * dfz * dfz), 0.05 * normal)
    fx = p.plan_margin * mux * normal
    traction = p.plan_margin * mux * (p.w_driven + p.k_df_driven * v2)
    return fy, ti.min(engine_force_max(p, v), traction), ti.min(fx, p.tb.sum() / p.radius)


@ti.func
def friction_left(p: ti.template(), v, kappa, fy_max):
    """Share of the friction circle left for longitudinal force after the cornering demand."""
    m = p.m_dry + p.fuel0
    u = m * v * v * ti.abs(kappa) / ti.max(fy_max, 1e-6)
    return ti.sqrt(ti.max(1.0 - u * u, 0.0))


@ti.func
def plan_lane(p: ti.template(), path: ti.template(), lane):
    """Fill path.plan[lane, :] and return the plan's lap (or run) time."""
    n = path.n[None]
    ds = path.ds[None]
    closed = path.closed[None] != 0
    m = p.m_dry + p.fuel0
    k_min = 0
    v_min = V_CAP
    for k in range(n):  # apex speeds: m v^2 |kappa| = Fy(v), by fixed-point iteration
        kap = ti.abs(path.curvature[k])
        v = V_CAP
        if kap > 1e-5:
            for _ in range(24):
                fy, _d, _b = envelope(p, v, v * v * kap)
                v = 0.5 * v + 0.5 * ti.min(ti.sqrt(fy / (m * kap)), V_CAP)
        path.plan[lane, k] = v
        if v < v_min:
            v_min = v
            k_min = k
    start = k_min if closed else 0
    steps = n if closed else n - 1
    v = path.plan[lane, start]
    if not closed:
        v = ti.min(p.v0, v)
        path.plan[lane, 0] = v
    for j in range(steps):  # forward: accelerate out of every corner
        k = (start + j) % n
        k1 = (k + 1) % n
        fy, drive, _b = envelope(p, v, v * v * path.curvature[k])
        a = (drive * friction_left(p, v, path.curvature[k], fy) - p.k_drag * v * v) / m
        v = ti.min(ti.sqrt(ti.max(v * v + 2.0 * a * ds, 0.0)), path.plan[lane, k1])
        path.plan[lane, k1] = v
    start_b = k_min if closed else n - 1
    v = path.plan[lane, start_b]
    for j in range(steps):  # backward: brake into every corner
        k = (start_b - j + n) % n
        k0 = (k - 1 + n) % n
        fy, _d, brake = envelope(p, v, v * v * path.curvature[k])
        a = (brake * friction_left(p, v, path.curvature[k], fy) + p.k_drag * v * v) / m
        v = ti.min(ti.sqrt(v * v + 2.0 * a * ds), path.plan[lane, k0])
        path.plan[lane, k0] = v
    t = 0.0
    for k in range(steps):
        t += 2.0 * ds / ti.max(path.plan[lane, k] + path.plan[lane, (k + 1) % n], 1e-3)
    return t
