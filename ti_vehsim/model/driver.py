"""The driver: targets from the scene's sector program, path following, and the thesis's slip limiters.

A manoeuvre is a list of sectors (Erwood's "Path Creation and Following"): each says how to steer
(pure pursuit of a line y = const, a fixed angle with an optional yaw limit, or pure pursuit of the
scene's path), what to do with the pedals (open-loop throttle/brake, or hold a speed / follow the
path's speed plan, with feed-forward of the target's acceleration) and when the sector is over. Counter-steer opposes the drift (yaw minus course) and
its rate; the drift rate is yaw rate minus course rate (normal acceleration / speed), through a
first-order lag of ``reaction_time``. Steering is rate- and angle-limited. Traction control and
anti-lock then cut throttle/brake when the worst (driven) wheel's equivalent slip angle passes its
limit, exponentially or linearly, as in the thesis's appendix 1.6, watching the slip the step ends on
(``limited_pedal``).
"""

import numpy as np
import taichi as ti

from . import plan, powertrain
from .codes import ExitKind, SlipLimiter, Status, SteerMode, code
from .declare import Group, channel, integer, real
from .maths import DEG, TO_DEG, V_LOW, atan, atan2, clamp, sincos, wrap_angle
from .path import finish_station, point, stations_ahead

N_SECTORS = 32  # sectors a manoeuvre may have (the schema's limit)
LIMITER_BISECTIONS = 12  # the limited pedal within 1/8192 of its target (the bisection's 12 halvings)

PARAMS = Group("driver", [
    integer("tc_model", "-", "traction control: SlipLimiter exponential, linear or off"),
    integer("tc_longitudinal", "-", "1: traction control watches longitudinal slip only, 0: combined slip"),
    real("tc_max_slip", "deg", "traction control acts above this equivalent slip angle of a driven wheel"),
    real("tc_aggression", "-", "exponential: exponent x 50; linear: percent of pedal per degree over"),
    integer("abs_model", "-", "anti-lock: SlipLimiter exponential, linear or off"),
    integer("abs_longitudinal", "-", "1: anti-lock watches longitudinal slip only, 0: combined slip"),
    real("abs_max_slip", "deg", "anti-lock acts above this equivalent slip angle of any wheel"),
    real("abs_aggression", "-", "as tc_aggression, for the brake pedal"),
    real("counter_steer_gain", "s", "steer against the drift rate"),
    real("max_steer", "rad", "largest road-wheel angle"),
    real("max_steer_rate", "rad/s", "fastest road-wheel angle rate"),
    real("preview_time", "s", "pure-pursuit (and speed-plan) look-ahead time"),
    real("min_preview", "m", "shortest look-ahead distance"),
    real("speed_response_time", "s", "a speed error is corrected with the acceleration error / this"),
    real("pedal_preview", "s", "the speed plan is read this far ahead, for the pedals' and tyres' lag"),
    real("wide_line_lift", "1/s", "the target speed drops by this per metre the car runs wide of the line"),
    real("reaction_time", "s", "first-order lag of the drift rate the driver reacts to"),
    integer("run_average_course", "-", "1: the drift the driver steers against is yaw minus the course "
            "averaged over the whole run (the thesis code), 0: minus the car's own course"),
])

STATE = Group("driver", [
    real("steer", "rad", "front road-wheel angle"),
    real("throttle", "-", "throttle pedal after traction control"),
    real("brake", "-", "brake pedal after anti-lock"),
    real("drift", "rad", "yaw minus course (minus the body slip angle)"),
    real("drift_rate", "rad/s", "lagged drift rate the driver reacts to"),
    real("course_xy", "m^2/s^2", "run sum of the world velocities' product vx vy (run-averaged course)"),
    real("course_xx", "m^2/s^2", "run sum of the world x velocity squared (run-averaged course)"),
    real("course_mean", "rad", "the course averaged over the run, atan(sum vx vy / sum vx^2)"),
    real("course_mean_rate", "rad/s", "its rate over the last step"),
    integer("sector", "-", "current sector of the manoeuvre"),
    real("sector_start", "s", "time the current sector began"),
])

TRACE = (
    channel("steer", "rad", "front road-wheel angle", lambda s: s.driver.steer),
    channel("throttle", "-", "throttle pedal", lambda s: s.driver.throttle),
    channel("brake", "-", "brake pedal", lambda s: s.driver.brake),
)

SECTOR = Group("sector", [
    integer("steer_mode", "-", "SteerMode: line, fixed or path"),
    real("y_target", "m", "line: the line y = y_target"),
    real("steer", "rad", "fixed: road-wheel angle"),
    real("yaw_limit", "rad", "fixed: hold the yaw at this once passed (< 0: none)"),
    integer("counter", "-", "1: counter-steer against the drift"),
    real("throttle", "-", "open-loop throttle"),
    real("brake", "-", "open-loop brake"),
    real("speed", "m/s", "speed to hold (< 0: open-loop pedals)"),
    real("ramp", "m/s^2", "change of the held speed per second"),
    integer("plan", "-", "1: the target speed comes from the speed plan"),
    integer("exit_kind", "-", "ExitKind the exit watches"),
    real("exit_value", "-", "the sector ends when the watched quantity passes this"),
])


def params(vehicle, scene) -> dict:
    d = vehicle.driver
    tc, ab = d.traction_control, d.anti_lock
    return {
        "tc_model": code(SlipLimiter, tc.model), "tc_longitudinal": int(tc.slip == "longitudinal"),
        "tc_max_slip": tc.max_slip_deg, "tc_aggression": tc.aggression,
        "abs_model": code(SlipLimiter, ab.model), "abs_longitudinal": int(ab.slip == "longitudinal"),
        "abs_max_slip": ab.max_slip_deg, "abs_aggression": ab.aggression,
        "counter_steer_gain": d.counter_steer_gain, "max_steer": d.max_steer_deg * DEG,
        "max_steer_rate": d.max_steer_rate_deg_s * DEG, "preview_time": d.preview_time,
        "min_preview": d.min_preview, "speed_response_time": d.speed_response_time,
        "pedal_preview": d.pedal_preview, "wide_line_lift": d.wide_line_lift, "reaction_time": d.reaction_time,
        "run_average_course": int(d.drift_reference == "run_average"),
    }


def sector_arrays(scene, path) -> dict[str, np.ndarray]:
    """The manoeuvre as one array per SECTOR member (shared by every vehicle of a batch)."""
    out: dict[str, list] = {k: [] for k in SECTOR.names()}
    for s in scene.manoeuvre.sectors:
        neg = s.exit.kind in ("y_below", "speed_below")
        out["steer_mode"].append(code(SteerMode, s.steer))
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
            value = s.exit.value * path.length if path.closed else finish_station(path.ds, len(path.x)) * min(s.exit.value, 1.0)
        out["exit_kind"].append(code(ExitKind, s.exit.kind))
        out["exit_value"].append(-value if neg else value)
    return {k: np.array(v) for k, v in out.items()}


@ti.func
def slip_limit(target, slip_deg, model, max_slip_deg, aggression):
    """Pedal after slip limiting (thesis appendix 1.6; linear aggression in percent per degree)."""
    out = target
    if model != SlipLimiter.off and slip_deg > max_slip_deg and target > 0.0:
        if model == SlipLimiter.exponential:
            out = target * ti.pow(max_slip_deg / slip_deg, 0.02 * aggression)
        else:
            out = target - 0.01 * aggression * (slip_deg - max_slip_deg)
    return clamp(out, 0.0, 1.0)


@ti.func
def end_slip_deg(pedal, omega0, per_pedal, radius, u_new, slip_y, watched, longitudinal):
    """The equivalent slip angle [deg] of the worst watched wheel at the end of the step under ``pedal``:
    its speed ``omega0 + per_pedal x pedal`` (a wheel stops rather than turn backwards) against the
    ground speed ``u_new``; its longitudinal slip, or that combined with the lateral slip ``slip_y``."""
    sl = (omega0 + per_pedal * pedal) * radius - u_new
    sl = ti.select(u_new * (u_new + sl) < 0.0, -u_new, sl)
    sx = sl / ti.max(ti.max(ti.abs(u_new + sl), ti.abs(u_new)), V_LOW)
    worst = (ti.abs(sx) * watched).max()
    if longitudinal == 0:
        worst = (ti.sqrt(sx * sx + slip_y * slip_y) * watched).max()
    return atan(worst) * TO_DEG


@ti.func
def limited_pedal(target, model, max_slip_deg, aggression, longitudinal, watched, omega0, per_pedal, radius,
                  u_new, slip_y):
    """A slip limiter that watches the slip the step ends on: the pedal p in [0, target] with
    ``p = slip_limit(target, slip(p))`` (``end_slip_deg``). Against the slip at the start of the step
    this takes the step's delay out of the loop: the wheels settle within a few milliseconds, and a
    limiter one step behind them hunts and holds a slip that depends on dt. The same limiter as
    ``slip_limit`` as dt -> 0.

    The root of ``h(p) = p - slip_limit(target, slip(p))`` (continuous, negative at 0 and, where the
    limiter acts, positive at the target) by the ITP method (Oliveira and Takahashi, ACM TOMS 47(1),
    2020): a regula falsi step, truncated towards the midpoint and projected into a shrinking
    interval about it, so it ends within target / 2^(LIMITER_BISECTIONS + 1) of the root in at most
    one evaluation more than the bisection of [0, target] to that width, and in a few where h is
    smooth. One loop holds the single evaluation (one compiled copy of the end-slip model): first at
    the target (does the limiter act?), then at 0, then the ITP points."""
    top = clamp(target, 0.0, 1.0)
    out = top
    if model != SlipLimiter.off and top > 0.0:
        eps = top / (1 << (LIMITER_BISECTIONS + 1))  # half the width the bisection would end on
        k1 = 0.2 / top  # ITP's truncation k1 (b - a)^2 (k2 = 2); its projection radius halves each step
        a = 0.0
        b = top
        ya = 0.0
        yb = 0.0
        radius_j = top  # eps 2^(n_max - j), n_max = LIMITER_BISECTIONS + 1 (n0 = 1)
        j = -2
        while j <= LIMITER_BISECTIONS + 1:  # a runtime loop (ITP needs at most n_max steps); it ends at a break
            x = top
            if j == -1:
                x = 0.0
            elif j >= 0:
                mid = 0.5 * (a + b)
                r = radius_j - 0.5 * (b - a)
                x_f = (yb * a - ya * b) / (yb - ya)
                sigma = ti.select(mid >= x_f, 1.0, -1.0)
                delta = k1 * (b - a) * (b - a)
                x_t = ti.select(delta <= ti.abs(mid - x_f), x_f + sigma * delta, mid)
                x = ti.select(ti.abs(x_t - mid) <= r, x_t, mid - sigma * r)
                radius_j *= 0.5
            y = x - slip_limit(top, end_slip_deg(x, omega0, per_pedal, radius, u_new, slip_y, watched, longitudinal),
                               model, max_slip_deg, aggression)
            if j == -2:
                yb = y
                if y <= 0.0:  # within the limit at the target: the pedal stays
                    break
            elif j == -1:
                ya = y
                if y >= 0.0:  # the limit wants no pedal at all
                    out = 0.0
                    break
            elif y > 0.0:
                b = x
                yb = y
            elif y < 0.0:
                a = x
                ya = y
            else:
                a = x
                b = x
            j += 1
            if j >= 0:
                out = 0.5 * (a + b)
                if b - a <= 2.0 * eps:
                    break
    return out


@ti.func
def pure_pursuit(path: ti.template(), dp: ti.template(), idx, x, y, c_yaw, s_yaw, speed, wheelbase):
    """Road-wheel angle that puts the car's arc through the path point one look-ahead ahead."""
    lookahead = ti.max(dp.min_preview, dp.preview_time * speed)
    steps = stations_ahead(path, lookahead) + 1
    target = point(path, idx + steps)
    dx = target[0] - x
    dy = target[1] - y
    yb = -s_yaw * dx + c_yaw * dy
    l2 = ti.max(dx * dx + dy * dy, 1e-6)
    return atan(2.0 * wheelbase * yb / l2)


@ti.func
def drift_angle(vx, vy, speed):
    """Yaw minus course (= minus the body slip angle); zero below 1 m/s where it is undefined."""
    d = 0.0
    if speed > 1.0:
        d = -atan2(vy, vx)
    return d


@ti.func
def observe(p: ti.template(), s: ti.template(), speed, dt):
    """End of a step: the drift angle of the new state and, for the thesis code's reference, the course
    averaged over the run. The thesis code takes ``atand(vehiclevelocityy/vehiclevelocityx)`` over its
    whole history vectors: MATLAB's ``/`` of two row vectors is the least-squares slope
    sum(vy vx) / sum(vx^2), not the course of the current step."""
    s.driver.drift = drift_angle(s.chassis.vx, s.chassis.vy, speed)
    if p.driver.run_average_course != 0:
        sn, c = sincos(s.chassis.yaw)
        vxw = s.chassis.vx * c - s.chassis.vy * sn
        vyw = s.chassis.vx * sn + s.chassis.vy * c
        s.driver.course_xy += vxw * vyw
        s.driver.course_xx += vxw * vxw
        mean = atan(s.driver.course_xy / ti.max(s.driver.course_xx, 1e-9))
        s.driver.course_mean_rate = (mean - s.driver.course_mean) / dt
        s.driver.course_mean = mean


@ti.func
def pedals(p: ti.template(), s: ti.template(), speed, v_target, a_target, scrub, eng: ti.template()):
    """Throttle and brake that hold a speed target: the target's own acceleration plus the speed error
    over ``speed_response_time``, turned into a force with the car's mass and the rotating parts the
    wheels turn (the wheels, and the engine and gearbox while the clutch is engaged), drag, rolling
    resistance and ``scrub`` (what the tyres' lateral forces take from the speed in a corner), then into
    pedal travel with the force full throttle gives in the engaged gear, or the brakes' full force
    (feed-forward: the car brakes where its plan brakes, not after it is too fast)."""
    pp = p.powertrain
    R = p.tyre.radius
    error = v_target - speed
    a_cmd = error / p.driver.speed_response_time
    # feed-forward of the target's own acceleration, unless it would take the car further from it: a car
    # slower than a braking plan holds its speed until it meets the braking curve (and then follows it),
    # one faster than an accelerating plan lets it catch up
    if not ((a_target < 0.0 and error > 0.0) or (a_target > 0.0 and error < 0.0)):
        a_cmd += a_target
    ratio, full_torque, carrier = eng[0], eng[1], eng[2]
    spin = 4.0 * p.wheels.inertia + carrier
    force = (p.chassis.dry_mass + s.powertrain.fuel + spin / (R * R)) * a_cmd + plan.resistance(p, speed) + scrub
    full = full_torque * ratio * pp.efficiency / R
    brake_force = p.brakes.max_torque.sum() / p.tyre.radius
    return clamp(force / ti.max(full, 1.0), 0.0, 1.0), clamp(-force / brake_force, 0.0, 1.0)


@ti.func
def sector_steer(sec: ti.template(), p: ti.template(), s: ti.template(), path: ti.template(), drift, drift_rate,
                 speed, c_yaw, s_yaw):
    """Raw road-wheel angle target for the current sector, before the rate and angle limits
    (c_yaw, s_yaw: cos and sin of the heading)."""
    dp = p.driver
    cs = s.chassis
    wheelbase = p.chassis.wheelbase
    steer = 0.0
    counter = 0.0
    if sec.counter != 0:
        counter = -drift - dp.counter_steer_gain * drift_rate
    if sec.steer_mode == SteerMode.line:  # pure pursuit of the point one look-ahead down the line
        lookahead = ti.max(dp.min_preview, dp.preview_time * speed)
        dy = sec.y_target - cs.y
        yb = -s_yaw * lookahead + c_yaw * dy
        steer = atan(2.0 * wheelbase * yb / (lookahead * lookahead + dy * dy)) - dp.counter_steer_gain * drift_rate
    elif sec.steer_mode == SteerMode.fixed:
        steer = sec.steer + counter
        if sec.yaw_limit > 0.0:
            sgn = 1.0 if sec.steer >= 0.0 else -1.0
            if sgn * wrap_angle(cs.yaw) > sec.yaw_limit:
                steer = (sgn * sec.yaw_limit - wrap_angle(cs.yaw)) - drift
    else:
        steer = pure_pursuit(path, dp, s.path.index, cs.x, cs.y, c_yaw, s_yaw, speed,
                             wheelbase) - dp.counter_steer_gain * drift_rate
    return steer


@ti.func
def sector_pedals(sec: ti.template(), p: ti.template(), s: ti.template(), speed, t_in_sector, plan_speed, plan_accel,
                  scrub, eng: ti.template()):
    """Raw throttle and brake targets for the current sector, before the slip limiters."""
    throttle = sec.throttle
    brake = sec.brake
    if sec.plan != 0:
        throttle, brake = pedals(p, s, speed, plan_speed, plan_accel, scrub, eng)
    elif sec.speed >= 0.0:
        throttle, brake = pedals(p, s, speed, sec.speed + sec.ramp * t_in_sector, sec.ramp, scrub, eng)
    return throttle, brake


@ti.func
def exit_value(kind, s: ti.template(), speed, t_in_sector):
    """The quantity an exit condition watches."""
    v = s.chassis.distance
    if kind == ExitKind.x_above:
        v = s.chassis.x
    elif kind == ExitKind.y_above:
        v = s.chassis.y
    elif kind == ExitKind.y_below:
        v = -s.chassis.y
    elif kind == ExitKind.speed_below:
        v = -speed
    elif kind == ExitKind.time:
        v = t_in_sector
    elif kind == ExitKind.path:
        v = s.path.station
    return v


@ti.func
def rate_limit(current, target, max_angle, max_rate, dt):
    t = clamp(target, -max_angle, max_angle)
    step = max_rate * dt
    return current + clamp(t - current, -step, step)


@ti.func
def steering(p: ti.template(), s: ti.template(), sec: ti.template(), path: ti.template(), speed, c_yaw, s_yaw, dt):
    """The road-wheel angle at the end of this step, commanded from the state at its start (rate- and
    angle-limited); updates the lagged drift rate. It needs no tyre quantity, so it is known before the
    tyres are evaluated, and they see the wheel angle of the middle of the step (``step``)."""
    dp = p.driver  # read-only copies (``a = s.driver`` copies in Taichi: state is written as s.driver)
    cs = s.chassis
    # drift rate = yaw rate - course rate (course rate = normal acceleration / speed), through the
    # driver's first-order reaction lag (a finite difference of the drift angle, as the thesis
    # takes it, amplifies step-to-step noise into a steering limit cycle)
    course_rate = (cs.vx * cs.ay - cs.vy * cs.ax) / ti.max(speed * speed, 1.0)
    drift = s.driver.drift  # of this state: set at the end of the previous step (or by the reset)
    if dp.run_average_course != 0:  # the thesis code's reference: in effect yaw (and yaw-rate) feedback
        drift = cs.yaw - s.driver.course_mean
        course_rate = s.driver.course_mean_rate
    raw_rate = cs.yaw_rate - course_rate
    if speed <= 1.0:
        raw_rate = 0.0
    s.driver.drift_rate += (raw_rate - s.driver.drift_rate) * dt / (dp.reaction_time + dt)
    steer_t = sector_steer(sec, p, s, path, drift, s.driver.drift_rate, speed, c_yaw, s_yaw)
    steer = rate_limit(s.driver.steer, steer_t, dp.max_steer, dp.max_steer_rate, dt)
    if p.run.hold_still != 0:
        steer = 0.0
    return steer


@ti.func
def pedal_controls(p: ti.template(), s: ti.template(), sec: ti.template(), path: ti.template(), lane, speed,
                   omega0, per_throttle, per_brake, u_new, slip_y, scrub, eng: ti.template()):
    """Throttle and brake for this step (the speed plan and the feed-forward from the state at its
    start; scrub: the tyres' lateral forces' drag; eng: (ratio, full-throttle torque, carrier inertia)
    of the engine now). Traction control watches the driven wheels, anti-lock all four, at the end of the
    step (vec4s: ``omega0`` the speed each wheel ends the step on with no pedal, ``per_throttle`` and
    ``per_brake`` how much full throttle and full brake move it, ``u_new`` its ground speed at the
    end of the step, ``slip_y`` its lateral slip)."""
    dp = p.driver
    t_in = s.clock.t - s.driver.sector_start
    v_plan = 0.0
    a_plan = 0.0
    if p.run.has_path != 0 and sec.plan != 0:
        v_plan, a_plan = plan.target(p, path, lane, s.path.station, speed)
        # running wide of the line (outside of the turn): lift, by wide_line_lift per metre
        turn = ti.select(path.curvature[s.path.index] >= 0.0, 1.0, -1.0)
        v_plan -= dp.wide_line_lift * ti.max(-s.path.lateral_error * turn, 0.0)
    throttle_t, brake_t = sector_pedals(sec, p, s, speed, t_in, v_plan, a_plan, scrub, eng)
    # traction control with the brake at its target, then anti-lock with the limited throttle
    throttle = limited_pedal(throttle_t, dp.tc_model, dp.tc_max_slip, dp.tc_aggression, dp.tc_longitudinal,
                             p.powertrain.driven, omega0 + per_brake * clamp(brake_t, 0.0, 1.0), per_throttle,
                             p.tyre.radius, u_new, slip_y)
    brake = limited_pedal(brake_t, dp.abs_model, dp.abs_max_slip, dp.abs_aggression, dp.abs_longitudinal,
                          ti.Vector([1.0, 1.0, 1.0, 1.0]), omega0 + per_throttle * throttle, per_brake,
                          p.tyre.radius, u_new, slip_y)
    if p.run.hold_still != 0:
        throttle = 0.0
        brake = 1.0
    return throttle, brake


@ti.func
def advance_sector(p: ti.template(), s: ti.template(), sec: ti.template(), exit_before, speed, dt):
    """End the sector whose exit was passed during this step (the crossing time interpolated inside
    the step); after the last sector the run is over (status ok)."""
    exit_now = exit_value(sec.exit_kind, s, speed, s.clock.t - s.driver.sector_start)
    if exit_now > sec.exit_value:
        frac = clamp((sec.exit_value - exit_before) / ti.max(exit_now - exit_before, 1e-12), 0.0, 1.0)
        t_cross = s.clock.t - dt + frac * dt
        if s.driver.sector + 1 >= p.run.n_sectors:
            s.checks.status = Status.OK
            s.checks.status_time = t_cross
        else:
            s.driver.sector += 1
            s.driver.sector_start = t_cross
