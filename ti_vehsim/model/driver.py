"""The driver: targets from the scene's sector program, path following, and the thesis's slip limiters.

A manoeuvre is a list of sectors (Erwood's "Path Creation and Following"): each says how to steer
(pure pursuit of a line y = const, a fixed angle with an optional yaw limit, or pure pursuit of the
scene's path), what to
do with the pedals (open-loop throttle/brake, or hold a speed / follow the path's speed plan) and when
the sector is over. Counter-steer opposes the drift (yaw minus course) and its rate (gain ``csag``).
Traction control and anti-lock then cut throttle/brake when the worst (driven) wheel's slip passes its
limit, exponentially or linearly, as in the thesis's appendix 1.6.
"""

import taichi as ti

from .common import atan, atan2, clamp, wrap_angle

STEER_LINE = 0
STEER_FIXED = 1
STEER_PATH = 2

EXIT_DISTANCE = 0
EXIT_X_ABOVE = 1
EXIT_Y_ABOVE = 2
EXIT_Y_BELOW = 3
EXIT_SPEED_BELOW = 4
EXIT_TIME = 5
EXIT_PATH = 6

LIMIT_EXPONENTIAL = 0
LIMIT_LINEAR = 1
LIMIT_OFF = 2

# The path's x/y fields are stored with PATH_PAD stations of margin on each side (wrapped for a closed
# path, the end station repeated for an open one; engine.batch uploads them): the station search
# reads idx-2 .. idx+8 as straight-line code, without wrapping or clamping an index.
PATH_PAD = 16


@ti.func
def slip_limit(target, slip_deg, model, max_slip_deg, aggression):
    """Pedal after slip limiting (thesis appendix 1.6; linear aggression in percent per degree)."""
    out = target
    if model != LIMIT_OFF and slip_deg > max_slip_deg and target > 0.0:
        if model == LIMIT_EXPONENTIAL:
            out = target * ti.pow(max_slip_deg / slip_deg, 0.02 * aggression)
        else:
            out = target - 0.01 * aggression * (slip_deg - max_slip_deg)
    return clamp(out, 0.0, 1.0)


@ti.func
def path_point(path: ti.template(), k):
    """Path station k (wrapped for a closed path, clamped for an open one)."""
    n = path.n[None]
    i = k
    if path.closed[None] != 0:  # wrap by adding/subtracting n: an integer % costs an idiv (perf)
        while i >= n:
            i -= n
        while i < 0:
            i += n
    else:
        i = ti.min(ti.max(k, 0), n - 1)
    return ti.Vector([path.x[i + PATH_PAD], path.y[i + PATH_PAD]])


@ti.func
def path_track(path: ti.template(), idx, x, y):
    """Nearest path station near the previous one (unwrapped index), signed lateral offset (left +)."""
    best = idx
    best_d = 1e30
    base = idx + PATH_PAD  # idx is a station (0 <= idx < n), so base + j never leaves the padding
    for j in ti.static(range(-2, 9)):  # a step moves a car far less than 8 stations; narrow = fast, no jumps
        d = (path.x[base + j] - x) ** 2 + (path.y[base + j] - y) ** 2
        closer = d < best_d
        best_d = ti.select(closer, d, best_d)
        best = ti.select(closer, idx + j, best)
    if path.closed[None] == 0:
        best = ti.min(ti.max(best, 0), path.n[None] - 1)
    j0 = best
    if path.closed[None] == 0 and best >= path.n[None] - 1:
        j0 = best - 1
    p0 = path_point(path, j0)
    t = path_point(path, j0 + 1) - p0
    tn = t / ti.max(t.norm(), 1e-9)
    rel = ti.Vector([x, y]) - p0
    return best, tn[0] * rel[1] - tn[1] * rel[0]


@ti.func
def pure_pursuit(path: ti.template(), idx, x, y, c_yaw, s_yaw, speed, wheelbase, preview_time, min_preview):
    """Road-wheel angle that puts the car's arc through the path point one look-ahead ahead."""
    lookahead = ti.max(min_preview, preview_time * speed)
    steps = ti.cast(lookahead / path.ds[None], ti.i32) + 1
    target = path_point(path, idx + steps)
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
def sector_targets(sec: ti.template(), p: ti.template(), s: ti.template(), path: ti.template(), drift, drift_rate,
                   speed, t_in_sector, plan_speed, c_yaw, s_yaw):
    """Raw steer/throttle/brake targets for the current sector, before rate and slip limits
    (c_yaw, s_yaw: cos and sin of the heading)."""
    steer = 0.0
    counter = 0.0
    if sec.counter != 0:
        counter = -drift - p.csag * drift_rate
    if sec.steer_mode == STEER_LINE:  # pure pursuit of the point one look-ahead down the line
        lookahead = ti.max(p.min_preview, p.preview_time * speed)
        dy = sec.y_target - s.y
        yb = -s_yaw * lookahead + c_yaw * dy
        steer = atan(2.0 * p.wheelbase * yb / (lookahead * lookahead + dy * dy)) - p.csag * drift_rate
    elif sec.steer_mode == STEER_FIXED:
        steer = sec.steer + counter
        if sec.yaw_limit > 0.0:
            sgn = 1.0 if sec.steer >= 0.0 else -1.0
            if sgn * wrap_angle(s.yaw) > sec.yaw_limit:
                steer = (sgn * sec.yaw_limit - wrap_angle(s.yaw)) - drift
    else:
        steer = pure_pursuit(path, s.path_idx, s.x, s.y, c_yaw, s_yaw, speed, p.wheelbase, p.preview_time,
                             p.min_preview) - p.csag * drift_rate
    throttle = sec.throttle
    brake = sec.brake
    if sec.speed >= 0.0 or sec.plan != 0:
        v_target = sec.speed + sec.ramp * t_in_sector
        if sec.plan != 0:
            v_target = plan_speed
        u = p.speed_gain * (v_target - speed)
        throttle = clamp(u, 0.0, 1.0)
        brake = clamp(-u, 0.0, 1.0)
    return steer, throttle, brake


@ti.func
def sector_exit_value(kind, s: ti.template(), speed, t_in_sector):
    """The quantity an exit condition watches."""
    v = s.distance
    if kind == EXIT_X_ABOVE:
        v = s.x
    elif kind == EXIT_Y_ABOVE:
        v = s.y
    elif kind == EXIT_Y_BELOW:
        v = -s.y
    elif kind == EXIT_SPEED_BELOW:
        v = -speed
    elif kind == EXIT_TIME:
        v = t_in_sector
    elif kind == EXIT_PATH:
        v = s.path_s
    return v


@ti.func
def rate_limit(current, target, max_angle, max_rate, dt):
    t = clamp(target, -max_angle, max_angle)
    step = max_rate * dt
    return current + clamp(t - current, -step, step)

