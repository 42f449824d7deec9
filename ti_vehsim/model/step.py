"""One time step of one vehicle: the single composition of all subsystems.

Order within a step (all forces from the state at the start of the step):

1. the tyres' vertical loads (``ride``) on the road under each wheel (``road``, found at the end of
   the previous step);
2. the driver's steer (``driver``): the road-wheel angle at the end of the step, commanded from this
   state; the tyres see the angle of the middle of the step (extrapolated half a step from the
   start's and the end's), so the steering loop carries no delay of O(dt);
3. contact-patch velocities (with the suspension's toe, roll and bump steer), slips (the lateral slip
   lagged by the relaxation length: its state), tyre forces and camber (``tyre``, ``ride``);
4. drag and downforce (``aero``), and the planar chassis, second order (``chassis``): neither
   depends on the pedals;
5. the driver's throttle and brake: sector program, speed plan, traction control and anti-lock
   (``driver``, ``plan``);
6. drive torques and the engine's inertia on the differential's carrier (``powertrain``), or the
   electric motors, regeneration and the accumulator (``electric``), brake torques (``brakes``),
   rolling resistance (``tyre``);
7. wheel spin, linearly implicit in the tyre's longitudinal stiffness, then coupled through the
   differential (``wheels``); the change of the tyres' forces over the step (the new slips) goes back
   to the chassis (the trapezoid rule on them);
8. the road under each wheel at the end of the step, and the ride, implicit midpoint (``ride``),
   driven by the road's mid-step height and its mean rate over the step, with the suspension links'
   forces (roll centres, anti-dive and anti-squat) and the anti-roll bars;
9. gear shifts and fuel (``powertrain``), where on the path the car now is and the split times
   (``path``), the end of a sector (``driver``).

The checks (``checks``) and the metrics (``measure``) follow the step in the rollout kernel. The
``run`` parameters and ``clock`` state are the step's own.
"""

import numpy as np
import taichi as ti

from . import aero, brakes, chassis, checks, driver, electric, path, plan, powertrain, ride, road, tyre, wheels
from .declare import Group, channel, integer, real
from .maths import V_LOW, clamp, sincos

PARAMS = Group("run", [
    real("dt", "s", "time step"),
    real("initial_speed", "m/s", "speed at t = 0"),
    integer("n_sectors", "-", "sectors in the manoeuvre"),
    integer("trace_every", "-", "record a trace sample every this many steps"),
    integer("trace_slot", "-", "this vehicle's trace row (-1: not traced)"),
    integer("hold_still", "-", "1: post rig, the car is held in place"),
    integer("has_path", "-", "1: the scene has a path (track or circle) to follow"),
])

STATE = Group("clock", [
    real("t", "s", "simulated time"),
    integer("step", "-", "steps taken"),
    integer("n_trace", "-", "trace samples recorded"),
])

TRACE = (channel("t", "s", "time", lambda s: s.clock.t),)

#: every subsystem, in the order of their parameter and state groups and of the trace channels
SUBSYSTEMS = (chassis, ride, road, tyre, wheels, powertrain, electric, brakes, aero, driver, plan, path, checks)


def params(vehicle, scene, trace_hz: float | None = None) -> dict:
    hz = trace_hz or scene.trace_hz
    every = np.maximum(1, np.rint(1.0 / (hz * scene.dt))).astype(np.int64)  # rint: round()'s half to even
    return {"dt": scene.dt, "initial_speed": scene.manoeuvre.initial_speed,
            "n_sectors": len(scene.manoeuvre.sectors), "trace_every": every,
            "trace_slot": -1, "hold_still": int(scene.manoeuvre.hold_still),
            "has_path": int(scene.manoeuvre.circle is not None or scene.track is not None)}


# Sub-structs of the state are always written through ``s.<group>`` (or passed to a ti.func as a
# template, which is a reference): in Taichi ``a = s.chassis`` makes a copy.
@ti.func
def step(p: ti.template(), s: ti.template(), sectors: ti.template(), course: ti.template(),
         road_fields: ti.template(), lane):
    """Advance vehicle ``lane`` (parameters p, state s) by one step; returns the tyres' contact flags."""
    dt = p.run.dt
    speed = ti.sqrt(s.chassis.vx * s.chassis.vx + s.chassis.vy * s.chassis.vy)
    held = p.run.hold_still != 0

    # 1. tyre loads on the road found at the end of the previous step
    zr = s.road.height
    zr_dot = (zr - s.road.height_prev) / dt
    fz, contact = ride.tyre_load(p.ride, s.ride.zu, s.ride.vzu, zr, zr_dot)

    # 2. steering: the angle at the end of the step, and the one the tyres see over it (mid-step)
    s_yaw, c_yaw = sincos(s.chassis.yaw)
    sec = sectors[s.driver.sector]
    steer = driver.steering(p, s, sec, course, speed, c_yaw, s_yaw, dt)
    steer_mid = clamp(steer + 0.5 * (steer - s.driver.steer), -p.driver.max_steer, p.driver.max_steer)

    # 3. tyres
    geo_steer = ti.Vector([0.0, 0.0, 0.0, 0.0])
    if p.ride.steer_geometry != 0:  # a runtime switch: toe, roll and bump steer cost nothing when all zero
        geo_steer = ride.wheel_steer(p.chassis, p.ride, s.ride)
    u_w, v_w, cs_w, sn_w = tyre.wheel_velocities(p.chassis, s.chassis.vx, s.chassis.vy, s.chassis.yaw_rate,
                                                   steer_mid, geo_steer, p.ride.steer_geometry)
    sx, sy = tyre.slips(u_w, v_w, s.wheels.omega, p.tyre.radius)
    relaxing = p.tyre.relaxation_length > 0.0  # a runtime switch: an instant tyre pays nothing
    sy_start = sy
    if relaxing:  # the lagged slip (a state) makes the force; the kinematic one drives it (at the start: the
        # wheel angle half a step before steer_mid)
        cs0, sn0 = tyre.turned(cs_w, sn_w, steer - steer_mid)
        _u0, v0 = tyre.patch_velocities(p.chassis, s.chassis.vx, s.chassis.vy, s.chassis.yaw_rate, cs0, sn0)
        sy_start = -v0 / tyre.slip_speed(s.wheels.omega, u_w, p.tyre.radius)
        sy = s.tyre.slip_y
    fx_w, fy_w, kx, ky, ky_t = tyre.forces(p.tyre, sx, sy, fz)
    if p.tyre.camber_stiffness > 0.0 or p.tyre.camber_grip_loss > 0.0:  # runtime: no camber, no cost
        grip, thrust = tyre.camber_terms(p.tyre, fz, ride.inclination(p.chassis, p.ride, s.ride))
        fy_w = fy_w * grip + thrust
        ky *= grip  # the slip stiffnesses of the force the chassis feels
        ky_t *= grip
    if held:
        fx_w *= 0.0
        fy_w *= 0.0

    # 4. drag and downforce (``aero``); the planar chassis, second order (``chassis``): neither depends on
    # the pedals, so the pedals can look at the slip the wheels will end the step on
    exit_before = driver.exit_value(sec.exit_kind, s, speed, s.clock.t - s.driver.sector_start)
    drag, df_front, df_rear = aero.loads(p.aero, s.chassis.vx)
    scrub = tyre.scrub(fy_w, cs_w, sn_w, s.chassis.vx, s.chassis.vy)
    vx0, yaw_rate0 = s.chassis.vx, s.chassis.yaw_rate
    fx_b, fy_b = tyre.to_body(fx_w, fy_w, cs_w, sn_w)
    mass = p.chassis.dry_mass + s.powertrain.fuel
    fx_tot, fy_tot = 0.0, 0.0
    if not held:
        fx_tot, fy_tot = chassis.planar_step(p.chassis, s.chassis, fx_b, fy_b, drag, mass, c_yaw, s_yaw, dt)
    else:
        fx_tot, fy_tot = chassis.accelerations(p.chassis, s.chassis, fx_b, fy_b, drag, mass)

    # 5. pedals
    ratio, rpm_w, rpm, full_torque, carrier_inertia, shifting = powertrain.engine(p.powertrain, s.powertrain,
                                                                                  s.wheels.omega, dt)
    electric_on = p.electric.on != 0
    spin = carrier_inertia  # rotating inertia the pedals' feed-forward counts beyond the wheels'
    w_motor = ti.Vector([0.0, 0.0, 0.0, 0.0])
    full_motor = ti.Vector([0.0, 0.0, 0.0, 0.0])
    discharge = 0.0
    if electric_on:  # the motors' torque in the engine's place; per-wheel motors' rotors on the wheels
        w_motor, full_motor, discharge = electric.motors(p, s, s.wheels.omega)
        full_torque = electric.available(p.electric, w_motor, full_motor, discharge)
        spin += p.electric.rotor_inertia.sum()
    # the slip each wheel ends the step on with no pedal, and what full throttle and full brake add to it
    # (the powertrain's torque per unit throttle, the brakes' per unit pedal, as the feed-forward sees them)
    u_new, v_new = tyre.patch_velocities(p.chassis, s.chassis.vx, s.chassis.vy, s.chassis.yaw_rate, cs_w, sn_w)
    inertia = ti.Vector([p.wheels.inertia, p.wheels.inertia, p.wheels.inertia, p.wheels.inertia])
    if electric_on:
        inertia += p.electric.rotor_inertia
    t_rest = p.wheels.bearing_friction + tyre.rolling_resistance(p.tyre, fz, u_w)
    g = wheels.gain(s.wheels.omega, u_w, kx, inertia, p.tyre.radius, dt)
    _t, drive_full = powertrain.drive(p.powertrain, ratio, full_torque, 1.0, shifting)
    sgn = ti.select(s.wheels.omega >= 0.0, 1.0, -1.0)
    pt = p.powertrain
    throttle, brake = driver.pedal_controls(
        p, s, sec, course, lane, speed,
        wheels.coast_speeds(s.wheels.omega, u_w, u_new, fx_w, t_rest, inertia, p.tyre.radius, g, pt.driven,
                            pt.n_driven, carrier_inertia, dt),
        wheels.pedal_response(g * drive_full, g, pt.driven, pt.n_driven, carrier_inertia, dt),
        wheels.pedal_response(-sgn * g * brakes.torque(p.brakes, 1.0), g, pt.driven, pt.n_driven, carrier_inertia,
                              dt),
        u_new, sy, scrub, ti.Vector([ratio, full_torque, spin]))

    # 6. powertrain, brakes
    t_eng, t_drive = powertrain.drive(p.powertrain, ratio, full_torque, throttle, shifting)
    t_brake = brakes.torque(p.brakes, brake)
    if electric_on:  # motors (torque vectoring, power cap), regeneration first, the accumulator
        t_drive, t_brake = electric.drive(p, s, throttle, t_brake, s.wheels.omega, steer, w_motor, full_motor,
                                          discharge, vx0, yaw_rate0, dt)
    t_friction = t_brake + t_rest

    # 7. wheel spin, against the ground's motion at the end of the step; then the differential; the
    # tyres' forces at the end of the step (new slips; the longitudinal secant, the lateral tangent) back to the chassis
    omega = s.wheels.omega
    if not held:
        free = wheels.spin_step(omega, u_w, u_new, kx, fx_w, t_drive, t_friction, inertia, p.tyre.radius, dt)
        omega = wheels.couple(p.wheels, free, omega, g, p.powertrain.driven, p.powertrain.n_driven,
                              carrier_inertia, p.powertrain.differential, t_drive.dot(p.powertrain.driven), dt)
        d_new = tyre.slip_speed(omega, u_new, p.tyre.radius)
        sy_end = -v_new / d_new
        ky_v = ky / d_new
        u_mean = 0.5 * (ti.abs(u_w) + ti.abs(u_new))
        share = 0.0 * sy
        v1 = v_new  # where relaxing: the lateral velocities, and the wheel frames, at the end's wheel angles
        cs_end, sn_end = cs_w, sn_w
        if relaxing:  # the lagged slip at the end: relaxed over the step towards the kinematic slip, which
            # goes from the start's to the end's (wheel angles half a step either side of steer_mid)
            steer_end = clamp(steer_mid + (steer_mid - steer), -p.driver.max_steer, p.driver.max_steer)
            cs_end, sn_end = tyre.turned(cs_w, sn_w, steer_end - steer_mid)
            _u1, v1 = tyre.patch_velocities(p.chassis, s.chassis.vx, s.chassis.vy, s.chassis.yaw_rate, cs_end, sn_end)
            sy_end, share = tyre.relax(sy, sy_start, -v1 / d_new, u_mean, p.tyre.relaxation_length, dt)
            ky_v *= share
        chassis.end_of_step_forces(p.chassis, s.chassis, kx * ((omega * p.tyre.radius - u_new) / d_new - sx),
                                   ky_t * (sy_end - sy), kx / d_new, ky_v, cs_w, sn_w, mass, dt)
        if relaxing:  # the lag carried to the next step: relaxed towards the corrected end's slip (the lag
            # is linear in the end's slip: ``share`` of its change)
            _u, v_end = tyre.patch_velocities(p.chassis, s.chassis.vx, s.chassis.vy, s.chassis.yaw_rate, cs_end,
                                              sn_end)
            s.tyre.slip_y = sy_end + share * ((v1 - v_end) / d_new)
    else:
        omega *= 0.0

    # 8. the road at the end of the step; the ride
    zr_end = road.heights(p.road, road_fields, s.chassis.distance, (s.clock.step + 1) * dt, p.chassis.corner_x)
    m_sprung = p.chassis.sprung_mass + s.powertrain.fuel
    f_link = 0.0 * fy_b  # the links' vertical forces: none with roll centres on the ground and no anti
    f_anti = 0.0 * fx_b
    if p.ride.links != 0:
        f_link = ride.link_forces(p.ride, fy_b, m_sprung / mass)
        f_anti = ride.anti_forces(p.chassis, p.ride, fx_b, m_sprung / mass)
    f_body = ride.body_forces(p.chassis, p.ride, fx_tot, fy_b, f_link, f_anti, drag, df_front, df_rear,
                              p.powertrain.start_fuel - s.powertrain.fuel, m_sprung, mass)
    ride.ride_step(p.chassis, p.ride, s.ride, contact, 0.5 * (zr + zr_end), (zr_end - zr) / dt, f_body,
                   f_link + f_anti, m_sprung, dt)

    # 9. bookkeeping: wheels, powertrain, driver outputs, tyre outputs, path and sectors
    s.road.height_prev = zr
    s.road.height = zr_end
    s.driver.steer = steer
    powertrain.after_step(p.powertrain, s.powertrain, t_eng, rpm, rpm_w, shifting, dt)
    s.wheels.angle += dt * omega
    s.wheels.omega = omega
    s.clock.step += 1
    s.clock.t = s.clock.step * dt  # a count of steps: exact to the step in f32 as in f64 (a sum drifts)
    s.driver.throttle = throttle
    s.driver.brake = brake
    s.tyre.load = fz
    s.tyre.fx = fx_w
    s.tyre.fy = fy_w
    s.tyre.slip_ratio = sx
    s.tyre.slip_tan = -v_w / ti.max(ti.abs(u_w), V_LOW)  # tan(slip angle): its atan only where recorded
    new_speed = ti.sqrt(s.chassis.vx * s.chassis.vx + s.chassis.vy * s.chassis.vy)
    driver.observe(p, s, new_speed, dt)
    if p.run.has_path != 0:
        path.track(course, s.path, s.chassis.x, s.chassis.y, s.clock.t, dt, lane)
    driver.advance_sector(p, s, sec, exit_before, new_speed, dt)
    return contact
