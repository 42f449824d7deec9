"""The speed plan: each vehicle's quasi-steady-state (QSS) limit speed along the path, in the kernel.

The car is its four quasi-static wheel loads: static weight and downforce on each axle, longitudinal
load transfer ``m ax h / L`` (forward under braking, rearward under traction), lateral transfer
``m ay h`` split between the axles by their share of the roll stiffness (an unloaded inner wheel
stays at zero);
each tyre's peak forces from the car's own tyre model at its load (peak friction as a line in the load,
``tyre.grip_line``), and a friction ellipse per axle. Lateral force is shared by the axles as in steady
cornering, ``Fy_front = m ay b / L``, steered by the kinematic angle ``atan(L kappa)``, whose rearward
part (cornering scrub) the car must also overcome. With camber terms on the tyres, each wheel leans by
its static camber, its axle's compression under downforce and the steady body roll ``roll_gradient x
ay``; that scales its peak slip force and adds its camber thrust (``tyre.camber_terms``), which the
axle's lateral share need not take from the ellipse. Traction is the driven axle's ellipse, or the best gear's engine
force with the rotating parts it spins up (engine and gearbox, the wheels) counted as equivalent mass;
braking is both axles at the fixed brake bias and the brakes' torque; drag and rolling resistance act
throughout.

1. apex speeds: the largest steady cornering speed on each station's curvature (the lateral limit is a
   quadratic in v^2, solved exactly; then the driven axle must still overcome drag and rolling
   resistance inside its ellipse);
2. a forward pass at full traction and a backward pass at full braking (Heun steps in v^2, the load
   transfer solved by fixed-point iteration at each station), each capped by the apex speeds; closed
   paths start both at the slowest apex, so the plan is periodic.

Two plans are made per vehicle: at full grip, whose lap time is the ``plan_lap_time`` metric (the QSS
limit of this car on this track; a sweep that does not ask for that metric skips it), and at the
driver's ``grip_margin``, which the driver follows. The
library's QSS in ``ti_vehsim.track.speedplan`` is the independent reference this plan is tested against.
"""

import taichi as ti

from .declare import Group, host_vector, integer, real, vector
from .maths import RPM, G
from .powertrain import table_torque
from . import electric, ride, tyre

V_CAP = 120.0  # m/s: no plan is faster
STRAIGHT = 1e-5  # 1/m: a station of lower curvature is straight (its apex speed is the top speed)
BISECTIONS = 16  # halvings of the apex speed's bracket [0, quadratic root]: 0.3 mm/s at 20 m/s
CAMBER_BRACKET = 1.5  # the apex speed's bracket with camber: this x the quadratic root (a slick's thrust adds a few %)
AX_ITERATIONS = 5  # fixed-point iterations of the load transfer (contraction about mu h / L ~ 0.3)

PARAMS = Group("plan", [
    real("margin", "-", "share of the tyres' grip the driver's plan uses"),
    vector("grip", 4, "-, 1/N", "peak friction as lines in load: mu0_x, mu1_x, mu0_y, mu1_y"),
    real("roll_share_front", "-", "front axle's share of the lateral load transfer"),
    real("brake_bias_front", "-", "front share of the brake torque"),
    real("roll_gradient", "rad s^2/m", "steady body roll per unit lateral acceleration (the camber it makes)"),
    integer("full_grip", "-", "1: the full-grip plan is made as well (its lap time is plan_lap_time)"),
])
STATE = Group("plan", [])
TRACE = ()


def params(vehicle, scene) -> dict:
    return {"margin": vehicle.driver.grip_margin, "grip": host_vector(*tyre.grip_line(vehicle)),
            "roll_share_front": ride.roll_share_front(vehicle), "brake_bias_front": vehicle.brakes.bias_front,
            "roll_gradient": ride.roll_gradient(vehicle), "full_grip": 1}


@ti.func
def mass(p: ti.template()):
    return p.chassis.dry_mass + p.powertrain.start_fuel


@ti.func
def drive_accel(p: ti.template(), v):
    """Best acceleration the engine can give at speed v over the gears, the rotating parts it has to
    spin up counted (all four wheels and, once the clutch is engaged, the engine and gearbox I_e G^2,
    as equivalent mass I / R^2), with drag and rolling resistance:
    max over gears of (F_g - resistance) / (m + (I_e G_g^2 + 4 I_w) / R^2); an electric drive's force
    from its motors' envelope (``electric.plan_force``), its rotors as the rotating mass."""
    pp = p.powertrain
    R = p.tyre.radius
    m = mass(p)
    res = resistance(p, v)
    best = -1e30
    if p.electric.on != 0:  # the motors' envelope within the discharge limit; their rotors spun up
        spin = (4.0 * p.wheels.inertia + p.electric.rotor_inertia.sum() + pp.engine_inertia * pp.ratios[0] ** 2) / (R * R)
        best = (electric.plan_force(p, v) - res) / (m + spin)
    else:
        for k in range(pp.n_gears):  # a runtime loop: unrolled, its table look-ups made the kernel slow to load
            ratio = pp.ratios[k]
            rpm_w = v / R * ratio * RPM
            rpm = ti.max(rpm_w, pp.clutch_rpm)
            force = 0.0
            if rpm < pp.rev_limit:
                force = table_torque(pp, rpm) * ratio * pp.efficiency / R
            spin = 4.0 * p.wheels.inertia / (R * R)
            if rpm_w >= pp.clutch_rpm:  # the clutch engaged: the engine turns with the wheels
                spin += pp.engine_inertia * ratio * ratio / (R * R)
            best = ti.max(best, (force - res) / (m + spin))
    return best


@ti.func
def resistance(p: ti.template(), v):
    """Drag and rolling resistance at speed v [N]."""
    tp = p.tyre
    v2 = v * v
    load = mass(p) * G + (p.aero.downforce_front + p.aero.downforce_rear) * v2
    return p.aero.drag_factor * v2 + (tp.rolling_resistance + tp.rolling_resistance_speed * v2) * load


@ti.func
def _peak(mu0, mu1, fz, scale):
    return scale * ti.max(mu0 + mu1 * fz, 0.05) * fz


@ti.func
def steer_terms(p: ti.template(), kappa):
    """The front wheels' steer in a steady turn of curvature |kappa| (the kinematic angle, atan(L
    kappa)): (1 / cos, sin) of it, by which the front tyres' lateral force must grow to hold its share
    of the cornering force, and the part of it that drags the car back (cornering scrub)."""
    x = p.chassis.wheelbase * kappa
    r = ti.sqrt(1.0 + x * x)
    return r, x / r


@ti.func
def scrub(p: ti.template(), v, kappa):
    """Cornering scrub [N]: the front tyres' lateral force, steered, against the car's motion."""
    inv_cos, sin_d = steer_terms(p, kappa)
    b = -p.chassis.corner_x[2]
    return mass(p) * v * v * kappa * b / p.chassis.wheelbase * inv_cos * sin_d


@ti.func
def axles(p: ti.template(), v, ax, kappa, scale):
    """Longitudinal force each axle has left after its share of the cornering force, at speed v on
    curvature |kappa| with acceleration ax, tyre grip scaled by ``scale``; negative where an axle cannot
    hold its lateral share (the speed is beyond the cornering limit)."""
    cp, pl = p.chassis, p.plan
    m = mass(p)
    ay = v * v * kappa
    L = cp.wheelbase
    a = cp.corner_x[0]
    b = -cp.corner_x[2]
    h = cp.cg_height
    v2 = v * v
    dlong = m * ax * h / L
    ff = ti.max(m * G * b / L + p.aero.downforce_front * v2 - dlong, 0.0)
    fr = ti.max(m * G * a / L + p.aero.downforce_rear * v2 + dlong, 0.0)
    t_f = cp.corner_y[0] - cp.corner_y[1]
    t_r = cp.corner_y[2] - cp.corner_y[3]
    fi = ti.max(0.5 * ff - pl.roll_share_front * m * ay * h / t_f, 0.0)
    ri = ti.max(0.5 * fr - (1.0 - pl.roll_share_front) * m * ay * h / t_r, 0.0)
    g = pl.grip
    fx_f = _peak(g[0], g[1], ff - fi, scale) + _peak(g[0], g[1], fi, scale)
    fx_r = _peak(g[0], g[1], fr - ri, scale) + _peak(g[0], g[1], ri, scale)
    fz = ti.Vector([fi, ff - fi, ri, fr - ri])  # FL, FR, RL, RR in a left turn: the right wheels outer
    peak_y = ti.Vector([_peak(g[2], g[3], fz[w], scale) for w in ti.static(range(4))])
    thrust = 0.0 * fz
    if camber_on(p):
        peak_y, thrust = _cambered(p, v2, ay, fz, peak_y, scale)
    fy_f = peak_y[1] + peak_y[0]
    fy_r = peak_y[3] + peak_y[2]
    thrust_f = thrust[0] + thrust[1]
    thrust_r = thrust[2] + thrust[3]
    inv_cos, _sin = steer_terms(p, kappa)
    uf = ti.abs(m * ay * b / L * inv_cos - thrust_f) / ti.max(fy_f, 1e-9)
    ur = ti.abs(m * ay * a / L - thrust_r) / ti.max(fy_r, 1e-9)
    left_f = ti.select(uf <= 1.0, fx_f * ti.sqrt(ti.max(1.0 - uf * uf, 0.0)), -1.0)
    left_r = ti.select(ur <= 1.0, fx_r * ti.sqrt(ti.max(1.0 - ur * ur, 0.0)), -1.0)
    return left_f, left_r


@ti.func
def camber_on(p: ti.template()):
    """The tyres have camber terms (a runtime switch, as the step's)."""
    return p.tyre.camber_stiffness > 0.0 or p.tyre.camber_grip_loss > 0.0


@ti.func
def _cambered(p: ti.template(), v2, ay, fz, peak_y, scale):
    """Each wheel's peak lateral force from slip and its camber thrust (vec4s) in a steady left turn at
    ay (speed^2 v2; fz: the loads FL, FR, RL, RR, the right wheels outer; peak_y: their peak lateral
    forces upright): the body rolled by ``roll_gradient`` ay, the axles compressed by their downforce,
    each wheel's inclination (``ride.lean``) scaling its peak slip force and adding its thrust
    (``tyre.camber_terms``), the thrust scaled, as the peaks are, by the plan's share of the grip."""
    rp = p.ride
    squash = ti.Vector([p.aero.downforce_front, p.aero.downforce_front, p.aero.downforce_rear,
                        p.aero.downforce_rear]) * v2 / (2.0 * rp.spring_rate)
    gamma = ride.lean(rp, squash, p.plan.roll_gradient * ay)
    grip, thrust = tyre.camber_terms(p.tyre, fz, gamma)
    return peak_y * grip, thrust * scale


@ti.func
def _traction(p: ti.template(), left_f, left_r):
    driven = p.powertrain.driven
    return ti.max(left_f, 0.0) * driven[0] + ti.max(left_r, 0.0) * driven[2]


@ti.func
def _braking(p: ti.template(), left_f, left_r):
    beta = p.plan.brake_bias_front
    tyres = ti.min(ti.max(left_f, 0.0) / ti.max(beta, 1e-6), ti.max(left_r, 0.0) / ti.max(1.0 - beta, 1e-6))
    return ti.min(tyres, p.brakes.max_torque.sum() / p.tyre.radius)


@ti.func
def ax_limit(p: ti.template(), v, kappa, scale, braking, engine_accel, ax0):
    """Longitudinal acceleration limit at speed v on curvature |kappa|: full traction (the tyres' limit,
    the undriven wheels spun up by their own tyres, or ``engine_accel``, whichever is lower) or full
    braking, self-consistent with its own load transfer (fixed-point iteration from ax0); cornering
    scrub, drag and rolling resistance act against the motion."""
    m = mass(p)
    res = resistance(p, v) + scrub(p, v, kappa)
    undriven = 4.0 - p.powertrain.n_driven
    m_tyres = m + undriven * p.wheels.inertia / (p.tyre.radius * p.tyre.radius)
    ax = ax0
    for _ in range(AX_ITERATIONS):  # a runtime loop: unrolled, it made the kernel slow to load
        left_f, left_r = axles(p, v, ax, kappa, scale)
        ax_new = 0.0
        if braking:
            ax_new = -(_braking(p, left_f, left_r) + res) / m
        else:
            ax_new = ti.min(engine_accel, (_traction(p, left_f, left_r) - res) / m_tyres)
        settled = ax_new == ax
        ax = ax_new
        if settled:  # a fixed point: further iterations would not change it
            break
    return ax


@ti.func
def _lateral_root(mu0, mu1, weight, k_df, share_q, demand, scale):
    """Largest w = v^2 with demand w <= scale (mu0 F + mu1 (F^2 / 2 + 2 dF^2)), F = weight + k_df w,
    dF = share_q w: the steady lateral limit of one axle on the grip line (a quadratic in w)."""
    a2 = scale * mu1 * (0.5 * k_df * k_df + 2.0 * share_q * share_q)
    a1 = scale * (mu0 * k_df + mu1 * weight * k_df) - demand
    a0 = scale * (mu0 * weight + 0.5 * mu1 * weight * weight)
    w = V_CAP * V_CAP
    if a2 < 0.0:
        w = (-a1 - ti.sqrt(ti.max(a1 * a1 - 4.0 * a2 * a0, 0.0))) / (2.0 * a2)
    elif a1 < 0.0:
        w = -a0 / a1
    return ti.min(ti.max(w, 0.0), V_CAP * V_CAP)


@ti.func
def steady_ok(p: ti.template(), v, kappa, scale):
    """Steady cornering at speed v on curvature |kappa|: both axles inside their lateral limit and the
    driven axle still able to overcome drag and rolling resistance."""
    left_f, left_r = axles(p, v, 0.0, kappa, scale)
    ok = left_f >= 0.0 and left_r >= 0.0
    if ok:
        res = resistance(p, v) + scrub(p, v, kappa)
        ok = _traction(p, left_f, left_r) >= res and drive_accel(p, v) >= scrub(p, v, kappa) / mass(p)
    return ok


@ti.func
def apex_speed(p: ti.template(), kappa, scale, guess):
    """Largest steady cornering speed on curvature |kappa| (capped at V_CAP), and where its bisection
    ended (the j of ``bisection_point``). ``guess``: where it ended at the previous station; any guess
    gives the same speed, a near one in fewer tests."""
    cp, pl, g = p.chassis, p.plan, p.plan.grip
    v = V_CAP
    if kappa > STRAIGHT:
        m = mass(p)
        L = cp.wheelbase
        a = cp.corner_x[0]
        b = -cp.corner_x[2]
        h = cp.cg_height
        t_f = cp.corner_y[0] - cp.corner_y[1]
        t_r = cp.corner_y[2] - cp.corner_y[3]
        inv_cos, _sin = steer_terms(p, kappa)
        w_f = _lateral_root(g[2], g[3], m * G * b / L, p.aero.downforce_front,
                            pl.roll_share_front * m * kappa * h / t_f, m * kappa * b / L * inv_cos, scale)
        w_r = _lateral_root(g[2], g[3], m * G * a / L, p.aero.downforce_rear,
                            (1.0 - pl.roll_share_front) * m * kappa * h / t_r, m * kappa * a / L, scale)
        v = ti.sqrt(ti.min(w_f, w_r))
        if camber_on(p):  # the quadratic leaves out the camber thrust, which can raise the limit
            v = ti.min(CAMBER_BRACKET * v, V_CAP)
    # the quadratic ignores an unloaded inner wheel and the driven axle's drag: bisect below it if
    # steady cornering is not possible there
    k = guess
    if not steady_ok(p, v, kappa, scale):
        k = _last_steady(p, v, kappa, scale, guess)
        v = bisection_point(v, k)
    return v, k


@ti.func
def bisection_point(v, j):
    """Where a bisection of [0, v] in BISECTIONS halvings ends (its lower end) when its decisions are the
    bits of j, most significant first (1: the midpoint was steady, the lower end moves up). Every
    midpoint a bisection tests is such a point, computed by the same float operations, so a search
    over j that tests these points ends on the bisection's own result, bit for bit."""
    lo = 0.0
    hi = v
    for b in range(BISECTIONS):  # a runtime loop, as the plan's others
        mid = 0.5 * (lo + hi)
        if (j >> (BISECTIONS - 1 - b)) & 1 != 0:
            lo = mid
        else:
            hi = mid
    return lo


@ti.func
def _last_steady(p: ti.template(), v, kappa, scale, guess):
    """The largest j whose ``bisection_point`` is steady (0 if none): what the bisection of [0, v] would
    end on, steady cornering being possible below a speed and not above it. Searched from ``guess``
    (the previous station's j: neighbouring stations end close together) by doubling steps, then
    halving the bracket: a few tests of steady cornering instead of the bisection's BISECTIONS."""
    top = (1 << BISECTIONS) - 1
    lo = ti.min(ti.max(guess, 0), top)  # largest j known steady (0 counts as steady)
    hi = top + 1  # smallest j known not steady (top + 1: none)
    # one loop with a single test of steady cornering (each call site is the whole car's steady-state
    # model compiled once more): 0 tests the guess, 1 steps up from it, 2 down, 3 halves the bracket
    phase = 0 if lo > 0 else 1
    step = 1
    while phase == 0 or hi - lo > 1:
        if phase == 1 and lo + step > top:
            phase = 3
        if phase == 2 and hi - step <= 0:
            phase = 3
        j = (lo + hi) // 2
        if phase == 0:
            j = lo
        elif phase == 1:
            j = lo + step
        elif phase == 2:
            j = hi - step
        ok = steady_ok(p, bisection_point(v, j), kappa, scale)
        if phase == 0:
            if ok:
                phase = 1
            else:
                hi = lo
                lo = 0
                phase = 2
        elif phase == 1:
            if ok:
                lo = j
                step *= 2
            else:
                hi = j
                phase = 3
        elif phase == 2:
            if ok:
                lo = j
                phase = 3
            else:
                hi = j
                step *= 2
        elif ok:
            lo = j
        else:
            hi = j
    return lo


@ti.func
def fill(p: ti.template(), path: ti.template(), lane, scale):
    """Fill path.plan[lane, :] with the QSS speeds at grip ``scale`` and return the lap (or run) time."""
    n = path.n[None]
    ds = path.ds[None]
    closed = path.closed[None] != 0
    k_min = 0
    v_min = V_CAP
    # q = 0: the steady limit on a straight, once (not at every straight station); then each station.
    # One call of apex_speed: each call site is the car's steady-state model compiled once more.
    v_top = V_CAP
    ended = 1 << (BISECTIONS - 1)
    for q in range(n + 1):
        k = q - 1
        kappa = 0.0
        if q > 0:
            kappa = ti.abs(path.curvature[k])
        v = v_top
        if q == 0 or kappa > STRAIGHT:
            v, ended = apex_speed(p, kappa, scale, ended)
        if q == 0:
            v_top = v
        else:
            path.plan[lane, k] = v
            if v < v_min:
                v_min = v
                k_min = k
    start = k_min if closed else 0
    steps = n if closed else n - 1
    v = path.plan[lane, start]
    if not closed:
        v = ti.min(p.run.initial_speed, v)
        path.plan[lane, 0] = v
    # Each pass's Heun step evaluates the limit at its end's predicted speed vp from the same start
    # ax0; where the step ends on vp itself (a capped station, or a limit that does not fall), the next
    # station's first evaluation would repeat it, operation for operation: it is taken over instead.
    ax = 0.0
    v_end = -1.0  # the last step's predicted end speed, and the limit there (a1)
    a_end = 0.0
    for j in range(steps):  # forward: accelerate out of every corner (Heun in v^2)
        k = (start + j) % n
        k1 = (k + 1) % n
        kap0 = ti.abs(path.curvature[k])
        kap1 = ti.abs(path.curvature[k1])
        cap = path.plan[lane, k1]
        if v == v_end:
            ax = a_end
        else:
            ax = ti.max(ax_limit(p, v, kap0, scale, False, drive_accel(p, v) - scrub(p, v, kap0) / mass(p), ax), 0.0)
        vp = ti.min(ti.sqrt(v * v + 2.0 * ax * ds), cap)
        a1 = ti.max(ax_limit(p, vp, kap1, scale, False, drive_accel(p, vp) - scrub(p, vp, kap1) / mass(p), ax), 0.0)
        a = ti.min(ax, 0.5 * (ax + a1))
        v = ti.min(ti.sqrt(ti.max(v * v + 2.0 * a * ds, 0.0)), cap)
        v_end = vp
        a_end = a1
        path.plan[lane, k1] = v
    start_b = k_min if closed else n - 1
    v = path.plan[lane, start_b]
    ax = 0.0
    v_end = -1.0
    for j in range(steps):  # backward: brake into every corner
        k = (start_b - j + n) % n
        k0 = (k - 1 + n) % n
        kap1 = ti.abs(path.curvature[k])
        kap0 = ti.abs(path.curvature[k0])
        cap = path.plan[lane, k0]
        if v == v_end:
            ax = a_end
        else:
            ax = ti.min(ax_limit(p, v, kap1, scale, True, 0.0, ax), 0.0)
        vp = ti.min(ti.sqrt(v * v - 2.0 * ax * ds), cap)
        a0 = ti.min(ax_limit(p, vp, kap0, scale, True, 0.0, ax), 0.0)
        a = ti.max(ax, 0.5 * (ax + a0))
        v = ti.min(ti.sqrt(v * v - 2.0 * a * ds), cap)
        v_end = vp
        a_end = a0
        path.plan[lane, k0] = v
    t = 0.0
    for k in range(steps):
        t += 2.0 * ds / ti.max(path.plan[lane, k] + path.plan[lane, (k + 1) % n], 1e-3)
    return t


@ti.func
def plan_lane(p: ti.template(), path: ti.template(), lane):
    """The full-grip plan's lap time (returned; NaN where ``full_grip`` is 0 and the driver's margin is
    below 1, so that plan is not made), and the driver's plan at its grip margin left in
    path.plan[lane, :]."""
    t_full = ti.math.nan
    passes = 2 if p.plan.margin < 1.0 else 1
    first = 1 if passes == 2 and p.plan.full_grip == 0 else 0
    for k in range(first, passes):  # a runtime loop, so the plan is compiled once
        t = fill(p, path, lane, ti.select(k == 0, 1.0, p.plan.margin))
        if k == 0:
            t_full = t
    return t_full


@ti.func
def target(p: ti.template(), path: ti.template(), lane, station, speed):
    """The plan's speed and acceleration ``pedal_preview`` seconds ahead of the car (``station``: its
    distance along the lap), interpolated at constant acceleration between stations."""
    n = path.n[None]
    ds = path.ds[None]
    x = (station + speed * p.driver.pedal_preview) / ds
    x = ti.select(x == x, x, 0.0)
    if path.closed[None] != 0:
        x = x - n * ti.floor(x / n)
    x = ti.min(ti.max(x, 0.0), n - 1.0)
    k = ti.min(ti.cast(x, ti.i32), n - 1)
    k1 = k + 1
    if k1 >= n:
        k1 = 0 if path.closed[None] != 0 else n - 1
    v0 = path.plan[lane, k]
    v1 = path.plan[lane, k1]
    a = (v1 * v1 - v0 * v0) / (2.0 * ds)
    v = ti.sqrt(ti.max(v0 * v0 + 2.0 * a * (x - k) * ds, 0.0))
    return v, a
