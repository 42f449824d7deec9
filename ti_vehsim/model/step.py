"""One time step of one vehicle: the single composition of all subsystems.

Order within a step (all forces from the state at the start of the step):
road -> tyre loads -> wheel kinematics and slips -> tyre forces -> driver (targets, steer rate,
traction control / anti-lock) -> powertrain and brakes -> aero -> planar chassis (semi-implicit
Euler) -> wheel spin (linearly implicit in the tyre's longitudinal stiffness, relative to the ground's
motion; brakes as Coulomb friction that never drives a wheel backwards) -> ride (implicit midpoint)
-> sector program and checks.
"""

import taichi as ti

from . import common as c
from .common import RPM, G, clamp, sincos
from .driver import (
    drift_angle,
    path_track,
    rate_limit,
    sector_exit_value,
    sector_targets,
    slip_limit,
)
from .powertrain import engine_torque, gear_ratio, next_gear, wheel_rpm
from .road import road_heights
from .tyre import slips, tyre_forces
from .vertical import ride_step, tyre_load


@ti.func
def plan_speed_at(path: ti.template(), lane, idx, speed, preview_time, min_preview):
    """Target speed from this vehicle's speed plan, looked up one preview ahead (never less than
    ``min_preview`` metres, so a standing start looks past its own zero-speed station)."""
    steps = ti.cast(ti.max(speed * preview_time, min_preview) / path.ds[None], ti.i32)
    n = path.n[None]
    k = idx + steps
    if path.closed[None] != 0:
        while k >= n:
            k -= n
    else:
        k = ti.min(k, n - 1)
    return path.plan[lane, k]


@ti.func
def step_lane(p: ti.template(), s: ti.template(), sectors: ti.template(), path: ti.template(), road: ti.template(),
              lane):
    dt = p.dt
    speed = ti.sqrt(s.vx * s.vx + s.vy * s.vy)

    # --- road and tyre loads ------------------------------------------------------------------
    zr = road_heights(s.distance, s.t, p.xc, p.seed, p.road_height, road, p.road_profile, p.road_time)
    zr_dot = (zr - s.zr_prev) / dt
    fz, contact = tyre_load(p, s.zu, s.vzu, zr, zr_dot)

    # --- wheel kinematics: contact-patch velocity in each wheel's frame -------------------------
    s_st, c_st = sincos(s.steer)  # only the front wheels steer
    s_yaw, c_yaw = sincos(s.yaw)
    cs_w = ti.Vector([c_st, c_st, 1.0, 1.0])
    sn_w = ti.Vector([s_st, s_st, 0.0, 0.0])
    u_b = s.vx - s.yaw_rate * p.yc
    v_b = s.vy + s.yaw_rate * p.xc
    u_w = u_b * cs_w + v_b * sn_w
    v_w = -u_b * sn_w + v_b * cs_w
    sx, sy = slips(u_w, v_w, s.omega, p.radius)
    fx_w, fy_w, kx, slip_eq_deg = tyre_forces(sx, sy, fz, p)
    if p.hold_still != 0:
        fx_w *= 0.0
        fy_w *= 0.0

    # --- driver ---------------------------------------------------------------------------------
    sec = sectors[s.sector]
    t_in = s.t - s.t_sector
    exit_prev = sector_exit_value(sec.exit_kind, s, speed, t_in)
    drift = s.drift  # of this state: set at the end of the previous step (or by the reset)
    # drift rate = yaw rate - course rate (course rate = normal acceleration / speed), through the
    # driver's first-order reaction lag (a finite difference of the drift angle, as the thesis
    # takes it, amplifies step-to-step noise into a steering limit cycle)
    course_rate = (s.vx * s.ay - s.vy * s.ax) / ti.max(speed * speed, 1.0)
    raw_rate = s.yaw_rate - course_rate
    if speed <= 1.0:
        raw_rate = 0.0
    s.drift_rate += (raw_rate - s.drift_rate) * dt / (p.reaction_time + dt)
    drift_rate = s.drift_rate
    v_plan = 0.0
    if p.has_path != 0:
        v_plan = plan_speed_at(path, lane, s.path_idx, speed, p.preview_time, p.min_preview)
    steer_t, throttle_t, brake_t = sector_targets(sec, p, s, path, drift, drift_rate, speed, t_in, v_plan,
                                                  c_yaw, s_yaw)
    steer = rate_limit(s.steer, steer_t, p.max_steer, p.steer_rate, dt)
    tc_slip = (slip_eq_deg * p.driven).max()
    abs_slip = ti.max(ti.max(slip_eq_deg[0], slip_eq_deg[1]), ti.max(slip_eq_deg[2], slip_eq_deg[3]))
    throttle = slip_limit(throttle_t, tc_slip, p.tc_model, p.tc_slip, p.tc_aggr)
    brake = slip_limit(brake_t, abs_slip, p.abs_model, p.abs_slip, p.abs_aggr)
    if p.hold_still != 0:
        throttle = 0.0
        brake = 1.0
        steer = 0.0

    # --- powertrain and brakes --------------------------------------------------------------------
    rpm_w = wheel_rpm(p, s.omega) * gear_ratio(p, s.gear)
    shifting = s.shift_timer > 0.0
    t_eng, rpm = engine_torque(p, rpm_w, throttle, shifting)
    ratio = gear_ratio(p, s.gear)
    t_drive = p.driven * (t_eng * ratio * p.eff / p.n_driven)
    inertia = ti.Vector([p.iw, p.iw, p.iw, p.iw])
    if rpm_w >= p.clutch_rpm:  # clutch engaged: the engine's inertia rides on the driven wheels
        inertia += p.driven * (p.i_engine * ratio * ratio / p.n_driven)
    t_friction = brake * p.tb + p.t_bear

    # --- aero -----------------------------------------------------------------------------------
    u_air = s.vx
    drag = p.k_drag * u_air * ti.abs(u_air)
    df_f = p.k_df_f * u_air * u_air
    df_r = p.k_df_r * u_air * u_air

    # --- planar chassis -------------------------------------------------------------------------
    fx_b = fx_w * cs_w - fy_w * sn_w
    fy_b = fx_w * sn_w + fy_w * cs_w
    mass = p.m_dry + s.fuel
    fx_tot = fx_b.sum() - drag
    fy_tot = fy_b.sum()
    mz = (p.xc * fy_b - p.yc * fx_b).sum()
    ax = fx_tot / mass
    ay = fy_tot / mass
    if p.hold_still == 0:
        s.vx += dt * (ax + s.yaw_rate * s.vy)
        s.vy += dt * (ay - s.yaw_rate * s.vx)
        s.yaw_rate += dt * mz / p.iz
        s.x += dt * (s.vx * c_yaw - s.vy * s_yaw)
        s.y += dt * (s.vx * s_yaw + s.vy * c_yaw)
        s.yaw += dt * s.yaw_rate
        s.distance += dt * ti.sqrt(s.vx * s.vx + s.vy * s.vy)

    # --- wheel spin ---------------------------------------------------------------------------
    # The stiff part of a wheel's spin is its slip velocity sl = omega R - u against the ground,
    # driven by the tyre's longitudinal stiffness. It is integrated linearly implicitly *relative to
    # the ground's own change* (u_new - u): a wheel that keeps a steady slip while the car accelerates
    # is an exact fixed point, so the effective wheel inertia carries no O(dt) error. Brakes and
    # bearing act as Coulomb friction: they can stop a wheel, never drive it backwards.
    omega = s.omega
    if p.hold_still == 0:
        s_n, c_n = sincos(steer)
        u_new = ((s.vx - s.yaw_rate * p.yc) * ti.Vector([c_n, c_n, 1.0, 1.0])
                 + (s.vy + s.yaw_rate * p.xc) * ti.Vector([s_n, s_n, 0.0, 0.0]))
        R = p.radius  # the four wheels as vectors, branch-free (selects), so they vectorise
        d = ti.max(ti.max(ti.abs(omega * R), ti.abs(u_w)), c.V_LOW)
        eps = dt * R * R * kx / (d * inertia)  # dt |d(dsl/dt)/d(sl)|, secant
        f_free = R * (t_drive - R * fx_w) / inertia
        dsl_fric = dt * R * t_friction / inertia
        sl = omega * R - u_w
        du = u_new - u_w
        # a turning wheel: friction opposes its spin; it stops rather than reverse
        sgn = ti.select(omega > 0.0, 1.0, -1.0)
        rolling = (u_new + sl + (dt * f_free - sgn * dsl_fric - du) / (1.0 + eps)) / R
        rolling = ti.select(rolling * sgn <= 0.0, 0.0, rolling)
        # a stopped wheel starts to turn only once the free torque beats the friction
        w_free = (u_new + sl + (dt * f_free - du) / (1.0 + eps)) / R
        hold = dsl_fric / R
        stopped = ti.select(ti.abs(w_free) > hold, w_free - hold * ti.select(w_free > 0.0, 1.0, -1.0), 0.0)
        omega = ti.select(omega != 0.0, rolling, stopped)
    else:
        omega *= 0.0

    # --- ride -----------------------------------------------------------------------------------
    m_sprung = p.m_s + s.fuel
    share = m_sprung / mass  # the part of the tyre forces that accelerates the sprung mass
    f_lx = share * fx_tot + drag  # drag acts on the body directly, at the CG height
    f_ly = share * fy_tot
    a = p.xc[0]
    b = -p.xc[2]
    f_body = ti.Vector([-(df_f + df_r) + (p.fuel0 - s.fuel) * G,
                        p.cg_h * f_ly,
                        -p.cg_h * f_lx + a * df_f - b * df_r])
    ride_step(p, s, contact, zr, zr_dot, f_body, m_sprung, dt)

    # --- bookkeeping ----------------------------------------------------------------------------
    s.spin += dt * omega
    s.omega = omega
    s.zr_prev = zr
    s.steer = steer
    s.shift_timer = ti.max(s.shift_timer - dt, 0.0)
    if not shifting:
        gear = next_gear(p, s.gear, rpm_w)
        if gear != s.gear:
            s.gear = gear
            s.shift_timer = p.shift_time
    s.fuel = ti.max(s.fuel - p.fuel_rate * ti.max(t_eng, 0.0) * rpm / RPM * dt, 0.0)
    s.t += dt
    s.throttle = throttle
    s.brake = brake
    s.rpm = rpm
    s.ax = ax
    s.ay = ay
    s.fz = fz
    s.fx = fx_w
    s.fy = fy_w
    s.slip_ratio = sx
    s.slip_tan = -v_w / ti.max(ti.abs(u_w), c.V_LOW)  # tan(slip angle): its atan only where recorded
    s.zr = zr
    new_speed = ti.sqrt(s.vx * s.vx + s.vy * s.vy)
    s.drift = drift_angle(s.vx, s.vy, new_speed)

    # --- path tracking and the sector program -----------------------------------------------------
    if p.has_path != 0:
        idx, lateral = path_track(path, s.path_idx, s.x, s.y)
        n = path.n[None]
        if path.closed[None] != 0:
            if idx >= n:
                idx -= n
                s.laps += 1
            elif idx < 0:
                idx += n
                s.laps -= 1
        s.path_idx = idx
        path_s_prev = s.path_s
        s.path_s = path.ds[None] * idx + path.length[None] * s.laps
        s.lateral_error = lateral
        if s.next_split < path.n_bounds[None]:  # timing line crossed: split time, inside the step
            b = path.bounds[s.next_split]
            if s.path_s >= b:
                frac = clamp((b - path_s_prev) / ti.max(s.path_s - path_s_prev, 1e-9), 0.0, 1.0)
                path.splits[lane, s.next_split] = s.t - dt + frac * dt
                s.next_split += 1
    exit_now = sector_exit_value(sec.exit_kind, s, new_speed, s.t - s.t_sector)
    if exit_now > sec.exit_value:
        frac = clamp((sec.exit_value - exit_prev) / ti.max(exit_now - exit_prev, 1e-12), 0.0, 1.0)
        t_cross = s.t - dt + frac * dt
        if s.sector + 1 >= p.n_sectors:
            s.status = c.OK
            s.status_time = t_cross
        else:
            s.sector += 1
            s.t_sector = t_cross
    return contact


@ti.func
def check_status(p: ti.template(), s: ti.template(), contact, path: ti.template()):
    """Flag a vehicle whose state has left the physical: it stops integrating, keeping its metrics."""
    st = s.status
    finite = True
    for v in ti.static([s.vx, s.vy, s.yaw_rate, s.z, s.roll, s.pitch, s.x, s.y]):
        if not (ti.abs(v) < 1e20):  # NaN compares false
            finite = False
    for w in ti.static(range(4)):
        if not (ti.abs(s.omega[w]) < 1e20 and ti.abs(s.zu[w]) < 1e20):
            finite = False
    speed = ti.sqrt(s.vx * s.vx + s.vy * s.vy)
    s.lift_timer = ti.select(contact > 0.5, 0.0, s.lift_timer + p.dt)
    if not finite:
        st = c.DIVERGED
    elif (speed > p.max_speed or ti.abs(s.yaw_rate) > p.max_yaw_rate or ti.abs(s.roll) > 0.5
          or ti.abs(s.pitch) > 0.5 or ti.abs(s.z) > 0.5):
        st = c.RUNAWAY
    elif s.lift_timer.max() > p.lift_time:
        st = c.LIFT_OFF
    elif speed > 3.0 and ti.abs(s.drift) > p.spin_limit:
        st = c.SPUN
    elif st == c.RUNNING and s.t >= p.max_time:
        st = c.TIMEOUT
    if p.has_path != 0:
        if st == c.RUNNING and ti.abs(s.lateral_error) > 0.5 * path.w[s.path_idx] + p.off_track_margin:
            st = c.OFF_TRACK
    if st != s.status:
        s.status = st
        s.status_time = s.t


@ti.func
def update_metrics(p: ti.template(), s: ti.template(), m: ti.template(), path: ti.template()):
    speed = ti.sqrt(s.vx * s.vx + s.vy * s.vy)
    m.distance = s.distance
    m.top_speed = ti.max(m.top_speed, speed)
    m.max_lateral_accel = ti.max(m.max_lateral_accel, ti.abs(s.ay))
    m.max_longitudinal_accel = ti.max(m.max_longitudinal_accel, s.ax)
    m.max_braking_decel = ti.max(m.max_braking_decel, -s.ax)
    m.min_wheel_load = ti.min(m.min_wheel_load, s.fz.min())
    m.max_wheel_load = ti.max(m.max_wheel_load, s.fz.max())
    m.max_roll = ti.max(m.max_roll, ti.abs(s.roll))
    m.max_pitch = ti.max(m.max_pitch, ti.abs(s.pitch))
    m.max_slip_angle = ti.max(m.max_slip_angle, ti.abs(s.slip_tan).max())  # |tan|: atan taken on download
    m.max_slip_ratio = ti.max(m.max_slip_ratio, ti.abs(s.slip_ratio).max())
    m.max_drift = ti.max(m.max_drift, ti.abs(s.drift))
    m.final_speed = speed
    if s.distance > 10.0:
        m.min_speed = ti.min(m.min_speed, speed)
    m.sim_time = s.t
    m.fuel_used = p.fuel0 - s.fuel
    if p.has_path != 0:
        m.max_lateral_error = ti.max(m.max_lateral_error, ti.abs(s.lateral_error))
        if ti.abs(s.lateral_error) > 0.5 * path.w[s.path_idx]:
            m.time_off_track += p.dt
    # understeer regression (ISO 4138): steer - L r / v against lateral acceleration, 0.1 .. 0.5 g
    if speed > 2.0 and ti.abs(s.ay) > 0.1 * G and ti.abs(s.ay) < 0.5 * G:
        xk = ti.abs(s.ay) / G
        yk = (s.steer - p.wheelbase * s.yaw_rate / speed) * (1.0 if s.ay >= 0.0 else -1.0) / c.DEG
        m.us_n += 1.0
        m.us_sx += xk
        m.us_sy += yk
        m.us_sxx += xk * xk
        m.us_sxy += xk * yk
