"""Planar chassis: the whole car's surge, sway and yaw under the tyre forces and drag, and the corner
geometry and static loads every other subsystem starts from.

    m (dvx/dt - r vy) = sum Fx - D,   m (dvy/dt + r vx) = sum Fy,   Iz dr/dt = sum (x_i Fy_i - y_i Fx_i)

integrated to second order with one evaluation of the tyre forces a step (``planar_step``): the
body-frame rotation terms (r vy, -r vx) by the implicit midpoint rule with the mean of the old and new
yaw rates (a Cayley rotation: exact in speed), the tyre forces as the mean of those at the start and
the end of the step (``end_of_step_forces``: the end's from the new slips, the longitudinal through
the tyre's secant stiffness, as the wheel step has it, the lateral through its tangent), positions,
heading and distance by the trapezoid rule (the mean body velocity turned through the heading of the
middle of the step); m = dry mass + fuel.
"""


from dataclasses import dataclass

import numpy as np
import taichi as ti

from .declare import Group, channel, host_vector, real, wheels
from .maths import G, kahan
from .tyre import to_body

PARAMS = Group("chassis", [
    real("dry_mass", "kg", "the whole car without fuel: sprung, driver and unsprung"),
    real("sprung_mass", "kg", "sprung mass with the driver, without fuel"),
    real("roll_inertia", "kg m^2", "sprung-mass roll inertia about the CG"),
    real("pitch_inertia", "kg m^2", "sprung-mass pitch inertia about the CG"),
    real("yaw_inertia", "kg m^2", "whole-car yaw inertia about the CG"),
    real("cg_height", "m", "CG height above the ground at static ride height"),
    real("wheelbase", "m", "wheelbase"),
    wheels("corner_x", "m", "wheel-centre x from the CG, forward +"),
    wheels("corner_y", "m", "wheel-centre y from the CG, left +"),
])

STATE = Group("chassis", [
    real("x", "m", "CG position, world x"),
    real("y", "m", "CG position, world y"),
    real("yaw", "rad", "heading, anticlockwise from world x"),
    real("vx", "m/s", "CG velocity along the body x axis"),
    real("vy", "m/s", "CG velocity along the body y axis"),
    real("yaw_rate", "rad/s", "yaw rate"),
    real("ax", "m/s^2", "body-frame longitudinal acceleration of the last step (force / mass)"),
    real("ay", "m/s^2", "body-frame lateral acceleration of the last step"),
    real("distance", "m", "distance travelled"),
    real("distance_carry", "m", "rounding error of the distance sum (compensated summation)"),
    real("x_carry", "m", "rounding error of the x sum"),
    real("y_carry", "m", "rounding error of the y sum"),
    real("yaw_carry", "rad", "rounding error of the yaw sum"),
])


@ti.func
def speed(s):
    return ti.sqrt(s.chassis.vx * s.chassis.vx + s.chassis.vy * s.chassis.vy)


TRACE = (
    channel("x", "m", "CG position, world x", lambda s: s.chassis.x),
    channel("y", "m", "CG position, world y", lambda s: s.chassis.y),
    channel("yaw", "rad", "heading", lambda s: s.chassis.yaw),
    channel("vx", "m/s", "body-frame longitudinal velocity", lambda s: s.chassis.vx),
    channel("vy", "m/s", "body-frame lateral velocity", lambda s: s.chassis.vy),
    channel("speed", "m/s", "CG speed", speed),
    channel("yaw_rate", "rad/s", "yaw rate", lambda s: s.chassis.yaw_rate),
    channel("ax", "m/s^2", "body-frame longitudinal acceleration", lambda s: s.chassis.ax),
    channel("ay", "m/s^2", "body-frame lateral acceleration", lambda s: s.chassis.ay),
    channel("distance", "m", "distance travelled", lambda s: s.chassis.distance),
)


@dataclass(frozen=True)
class Corners:
    """Corner geometry and static loads of one vehicle (FL, FR, RL, RR)."""

    xc: np.ndarray  # corner x from the CG (forward +) [m]
    yc: np.ndarray  # corner y from the CG (left +) [m]
    fs0: np.ndarray  # static suspension force (sprung weight on each corner) [N]
    ft0: np.ndarray  # static tyre load [N]
    m_unsprung: np.ndarray  # unsprung mass of each corner [kg]
    m_sprung: float  # sprung mass with driver and fuel [kg]
    m_total: float  # the whole car with fuel [kg]


def corners(v) -> Corners:
    """Corner positions and the static loads from the lever rule (axle split by the CG's distance from
    each axle, left/right split by its lateral offset)."""
    L = v.geometry.wheelbase
    a = v.cg.x
    b = L - a
    tf, tr, cy = v.geometry.track_front, v.geometry.track_rear, v.cg.y
    m_s = v.mass.sprung + v.mass.driver + v.mass.fuel
    mu = host_vector(v.mass.unsprung_front, v.mass.unsprung_front, v.mass.unsprung_rear, v.mass.unsprung_rear)
    w_front, w_rear = m_s * G * b / L, m_s * G * a / L
    fs0 = host_vector(
        w_front * (0.5 * tf + cy) / tf, w_front * (0.5 * tf - cy) / tf,
        w_rear * (0.5 * tr + cy) / tr, w_rear * (0.5 * tr - cy) / tr,
    )
    return Corners(
        xc=host_vector(a, a, -b, -b),
        yc=host_vector(0.5 * tf - cy, -0.5 * tf - cy, 0.5 * tr - cy, -0.5 * tr - cy),
        fs0=fs0,
        ft0=fs0 + mu * G,
        m_unsprung=mu,
        m_sprung=m_s,
        m_total=m_s + mu.sum(axis=-1),
    )


def params(vehicle, scene) -> dict:
    c = corners(vehicle)
    fuel = vehicle.mass.fuel
    return {"dry_mass": c.m_total - fuel, "sprung_mass": c.m_sprung - fuel, "roll_inertia": vehicle.inertia.roll,
            "pitch_inertia": vehicle.inertia.pitch, "yaw_inertia": vehicle.inertia.yaw, "cg_height": vehicle.cg.z,
            "wheelbase": vehicle.geometry.wheelbase, "corner_x": c.xc, "corner_y": c.yc}


def initial_state(vehicle, scene) -> dict:
    """Rolling at the scene's initial speed; on a track, on the start line pointing down the track."""
    out = {"vx": scene.manoeuvre.initial_speed}
    if scene.track is not None:
        g = scene.track.geometry()
        out.update(x=float(g.x[0]), y=float(g.y[0]), yaw=float(g.heading[0]))
    return out


@ti.func
def planar_step(cp: ti.template(), cs: ti.template(), fx_body, fy_body, drag, mass, c_yaw, s_yaw, dt):
    """Advance surge, sway and yaw by dt under the body-frame tyre forces (vec4) and drag (c_yaw, s_yaw:
    the heading at the start of the step). Returns the summed forces (sum Fx - drag, sum Fy)."""
    fx_tot = fx_body.sum() - drag
    fy_tot = fy_body.sum()
    mz = (cp.corner_x * fy_body - cp.corner_y * fx_body).sum()
    cs.ax = fx_tot / mass
    cs.ay = fy_tot / mass
    vx0, vy0 = cs.vx, cs.vy
    r0 = cs.yaw_rate
    cs.yaw_rate += dt * mz / cp.yaw_inertia
    # v' = a + r (vy, -vx): the rotation by the implicit midpoint rule with r at mid-step, solved in
    # closed form, (1 + h^2) v1 = (I + h J)(v0 + dt a + h J v0) with h = dt r_mid / 2, J (x, y) = (y, -x)
    h = 0.25 * dt * (r0 + cs.yaw_rate)
    bx = vx0 + dt * cs.ax + h * vy0
    by = vy0 + dt * cs.ay - h * vx0
    k = 1.0 / (1.0 + h * h)
    cs.vx = (bx + h * by) * k
    cs.vy = (by - h * bx) * k
    # the heading of the middle of the step (it turns by h): cos/sin from the start's, to second order
    c_mid = c_yaw - h * s_yaw - 0.5 * h * h * c_yaw
    s_mid = s_yaw + h * c_yaw - 0.5 * h * h * s_yaw
    ux = 0.5 * (vx0 + cs.vx)
    uy = 0.5 * (vy0 + cs.vy)
    # positions, heading and distance grow without bound (laps): compensated sums keep a float32 run on
    # the float64 one over a whole endurance
    cs.x, cs.x_carry = kahan(cs.x, cs.x_carry, dt * (ux * c_mid - uy * s_mid))
    cs.y, cs.y_carry = kahan(cs.y, cs.y_carry, dt * (ux * s_mid + uy * c_mid))
    cs.yaw, cs.yaw_carry = kahan(cs.yaw, cs.yaw_carry, 2.0 * h)
    speed_end = ti.sqrt(cs.vx * cs.vx + cs.vy * cs.vy)
    cs.distance, cs.distance_carry = kahan(cs.distance, cs.distance_carry,
                                           0.5 * dt * (ti.sqrt(vx0 * vx0 + vy0 * vy0) + speed_end))
    return fx_tot, fy_tot


@ti.func
def end_of_step_forces(cp: ti.template(), cs: ti.template(), dfx_w, dfy_w, kx_u, ky_v, cs_w, sn_w, mass, dt):
    """Second half of the trapezoid on the tyre forces: ``dfx_w``, ``dfy_w`` (vec4, wheel frame) are how
    much each tyre's longitudinal and lateral force changed over the step (the new slips times the
    tyre's stiffnesses: the longitudinal secant, the lateral tangent); half of each, turned into the
    body frame, acts on the velocities and the yaw rate over the step. Linearly implicit in those
    changes, one axis at a time (``kx_u``, ``ky_v``: each tyre's secant dFx/du and dFy/dv, N s/m), as
    the change itself lowers the slip: with stiff tyres at walking pace an explicit half step would
    overshoot and can hold the car still. The secants there keep the divisor above 1 (a tangent turns
    negative past the force's peak); what they change is of third order in dt."""
    h = 0.5 * dt / mass
    hz = 0.5 * dt / cp.yaw_inertia
    dfx_b, dfy_b = to_body(dfx_w, dfy_w, cs_w, sn_w)
    dmz = (cp.corner_x * dfy_b - cp.corner_y * dfx_b).sum()
    cs.vx += h * dfx_b.sum() / (1.0 + h * (kx_u * cs_w * cs_w + ky_v * sn_w * sn_w).sum())
    cs.vy += h * dfy_b.sum() / (1.0 + h * (kx_u * sn_w * sn_w + ky_v * cs_w * cs_w).sum())
    cs.yaw_rate += hz * dmz / (1.0 + hz * (ky_v * cp.corner_x * cp.corner_x + kx_u * cp.corner_y * cp.corner_y).sum())


@ti.func
def accelerations(cp: ti.template(), cs: ti.template(), fx_body, fy_body, drag, mass):
    """The same forces on a car held in place (post rig): accelerations recorded, nothing moves."""
    fx_tot = fx_body.sum() - drag
    fy_tot = fy_body.sum()
    cs.ax = fx_tot / mass
    cs.ay = fy_tot / mass
    return fx_tot, fy_tot
