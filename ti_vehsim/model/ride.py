"""Ride: sprung-mass heave/roll/pitch and four quarter-cars, integrated by the implicit midpoint rule.

Coordinates are displacements from the static equilibrium (spring perches set so the car sits at its
design ride height): body q_b = (z, roll, pitch), wheel centres zu_i. Corner i of the body moves by
zc_i = J_i . q_b with J_i = (1, y_i, -x_i) (x_i, y_i: corner position from the CG; small angles).
Suspension (spring + damper between body corner and wheel) and tyre (spring + damper between wheel and
road, only while in contact: a tyre never pulls, Fz >= 0) are linear, so one step of the implicit
midpoint rule is a linear solve; the four wheels are eliminated (Schur complement) leaving a 3x3
system for the body. The rule is A-stable, second order, and conserves the energy of the undamped
linear system exactly, so the 20-28 kN s/m dampers of the thesis car on 8 kg wheels are no limit on dt.

External generalised forces on the body (``body_forces``): heave ``-(Fdf_front + Fdf_rear)`` plus the
weight of the fuel burnt; roll ``sum_i F_ly,i (h - h_rc,i)`` and pitch ``-h F_lx + a Fdf_front - b
Fdf_rear`` with ``F_ly,i = (m_s/m) Fy_i`` and ``F_lx = (m_s/m)(sum Fx - D) + D`` (the part of the tyre
forces that accelerates the sprung mass; drag acts on the body at the CG height); and the gravity
moment of a rolled or pitched body about its roll axis (the line through the roll centres) and the
ground.

Suspension geometry (``suspension.front/rear``): the links carry each wheel's lateral force to the
body through the axle's roll centre, at ``h_rc`` above the ground: the body feels it there (roll
moment ``F (h - h_rc)``, through the springs: the *elastic* load transfer) and the link's vertical
component, ``2 F_i h_rc / t`` at each wheel (``link_forces``), goes straight into the tyre (the
*geometric* transfer, Milliken RCVD ch. 18), its net on the body a jacking force. An anti-roll bar of
roll stiffness K_bar is a spring ``K_bar / t^2`` between the two suspension deflections of its axle
(energy ``K_bar (d_l - d_r)^2 / (2 t^2)``), so the wheels of an axle are solved as 2 x 2 blocks.
"""

import numpy as np
import taichi as ti

from .chassis import corners
from .declare import Group, channel, host_vector, integer, plain_numbers, real, wheel_channel, wheels
from .maths import G

PARAMS = Group("ride", [
    wheels("unsprung_mass", "kg", "unsprung mass of each corner"),
    wheels("spring_rate", "N/m", "suspension wheel rate of each corner"),
    wheels("damping", "N s/m", "suspension damping at each wheel"),
    real("tyre_rate", "N/m", "tyre vertical stiffness"),
    real("tyre_damping", "N s/m", "tyre vertical damping"),
    wheels("static_tyre_load", "N", "tyre load at static ride height (lever rule)"),
    wheels("roll_centre_height", "m", "height of each wheel's axle roll centre above the ground"),
    wheels("link_factor", "1/m", "vertical link force per N of the wheel's lateral force: +-2 h_rc / t (left +)"),
    wheels("bar_rate", "N/m", "anti-roll bar between the axle's two suspension deflections: K_bar / t^2"),
    real("roll_axis_height", "m", "height of the roll axis under the CG"),
    wheels("static_camber", "rad", "camber at static ride height, top of the wheel out +"),
    wheels("camber_roll", "-", "camber change to the road per unit body roll, in the roll's direction"),
    wheels("camber_bump", "rad/m", "camber change per metre of the axle's mean suspension compression"),
    wheels("anti_factor", "-", "vertical link force on the wheel per N of its sprung braking (front) or drive "
           "(rear) force: anti-dive and anti-squat"),
    wheels("toe", "rad", "static steer of each wheel from toe (to the left +)"),
    wheels("roll_steer", "-", "steer of each wheel per unit body roll (to the left +)"),
    wheels("bump_steer", "rad/m", "steer of each wheel per metre of its compression (to the left +)"),
    integer("steer_geometry", "-", "1: the wheels steer with toe, roll or bump (per-wheel steer angles)"),
    integer("bars", "-", "1: an anti-roll bar on either axle (the wheels are solved as 2 x 2 blocks)"),
    integer("links", "-", "1: roll centres off the ground or anti-dive/squat (the links carry vertical forces)"),
])

STATE = Group("ride", [
    real("z", "m", "sprung-mass heave from static, up +"),
    real("vz", "m/s", "heave rate"),
    real("roll", "rad", "roll, left side up +"),
    real("roll_rate", "rad/s", "roll rate"),
    real("pitch", "rad", "pitch, nose down +"),
    real("pitch_rate", "rad/s", "pitch rate"),
    wheels("zu", "m", "wheel-centre height from static"),
    wheels("vzu", "m/s", "wheel-centre vertical velocity"),
])

TRACE = (
    channel("z", "m", "sprung-mass heave from static", lambda s: s.ride.z),
    channel("vz", "m/s", "heave rate", lambda s: s.ride.vz),
    channel("roll", "rad", "roll, left side up +", lambda s: s.ride.roll),
    channel("roll_rate", "rad/s", "roll rate", lambda s: s.ride.roll_rate),
    channel("pitch", "rad", "pitch, nose down +", lambda s: s.ride.pitch),
    channel("pitch_rate", "rad/s", "pitch rate", lambda s: s.ride.pitch_rate),
    wheel_channel("zu", "m", "wheel-centre height from static", lambda s: s.ride.zu),
    wheel_channel("vzu", "m/s", "wheel-centre vertical velocity", lambda s: s.ride.vzu),
    wheel_channel("camber", "rad", "camber to the road, top of the wheel out + (negative: leaning in towards the "
                  "car, as static_camber_deg): static, bump and roll", lambda p, s: camber(p.chassis, p.ride, s.ride),
                  needs_params=True),
)


def params(vehicle, scene) -> dict:
    c = corners(vehicle)
    susp, tyre, g = vehicle.suspension, vehicle.tyre, vehicle.geometry
    axles = ((susp.front, g.track_front),) * 2 + ((susp.rear, g.track_rear),) * 2
    side = np.array([1.0, -1.0, 1.0, -1.0])

    def per_wheel(f):
        return host_vector(*(f(a, t) for a, t in axles))

    return {"unsprung_mass": c.m_unsprung,
            "spring_rate": per_wheel(lambda a, t: a.spring_rate),
            "damping": per_wheel(lambda a, t: a.damping),
            "tyre_rate": tyre.vertical_stiffness, "tyre_damping": tyre.vertical_damping, "static_tyre_load": c.ft0,
            "roll_centre_height": per_wheel(lambda a, t: a.roll_centre_height),
            "link_factor": side * per_wheel(lambda a, t: 2.0 * a.roll_centre_height / t),
            "bar_rate": per_wheel(lambda a, t: a.anti_roll_bar / t ** 2),
            "roll_axis_height": roll_axis_height(vehicle),
            "static_camber": np.radians(per_wheel(lambda a, t: a.static_camber_deg)),
            "camber_roll": per_wheel(lambda a, t: a.camber_roll),
            "camber_bump": per_wheel(lambda a, t: a.camber_bump),
            "anti_factor": anti_factors(vehicle),
            "toe": -side * np.radians(per_wheel(lambda a, t: a.toe_deg)),
            "roll_steer": per_wheel(lambda a, t: a.roll_steer),
            "bump_steer": -side * per_wheel(lambda a, t: a.bump_steer),
            "steer_geometry": any_nonzero(*(v for a in (susp.front, susp.rear)
                                             for v in (a.toe_deg, a.roll_steer, a.bump_steer))),
            "bars": any_nonzero(susp.front.anti_roll_bar, susp.rear.anti_roll_bar),
            "links": any_nonzero(susp.front.roll_centre_height, susp.rear.roll_centre_height, susp.anti_dive,
                                 susp.anti_squat)}


def any_nonzero(*values):
    """1 where any of the values is not zero, else 0 (per lane where they are arrays over lanes): a
    runtime switch, so that a car without the feature pays nothing for it."""
    if plain_numbers(values):
        return int(any(v != 0.0 for v in values))
    on = np.any(np.stack(np.broadcast_arrays(*(np.not_equal(v, 0.0) for v in values))), axis=0)
    return int(on) if np.ndim(on) == 0 else on.astype(int)


def anti_factors(vehicle) -> np.ndarray:
    """Per wheel, the vertical link force on it per N of its sprung longitudinal force (up +): the front
    links carry ``anti_dive`` of the braking transfer ``m ax h / L`` from the front brakes' share of it
    (the brake bias), the rear links ``anti_squat`` of the traction transfer from the rear's share of the
    drive: ``anti (h / L) / share`` (RCVD ch. 17, the side-view swing arm's tan(theta))."""
    s, h, L = vehicle.suspension, vehicle.cg.z, vehicle.geometry.wheelbase
    bias = np.maximum(vehicle.brakes.bias_front, 1e-6)
    rear_drive = {"rear": 1.0, "all": 0.5, "front": 1.0}[vehicle.powertrain.driven_axle]
    front, rear = s.anti_dive * h / L / bias, -s.anti_squat * h / L / rear_drive
    return host_vector(front, front, rear, rear)


def roll_axis_height(vehicle) -> float:
    """Height of the roll axis (the line through the two roll centres) under the CG."""
    L, a = vehicle.geometry.wheelbase, vehicle.cg.x
    s = vehicle.suspension
    return s.front.roll_centre_height + (s.rear.roll_centre_height - s.front.roll_centre_height) * a / L


def roll_gradient(vehicle) -> float:
    """Steady body roll per unit lateral acceleration [rad per m/s^2] (left side up + in a left turn):
    the statics of each axle's springs and bar in series with its tyres, the axles' sprung lateral
    forces ``m_s ay b / L`` and ``m_s ay a / L`` through their roll centres (the geometric part rolls
    the body through the tyres' compliance only), and gravity's moment of the rolled body about the
    roll axis. The speed plan's camber in a turn (the unsprung mass at the ground, as in the ride)."""
    c, s = corners(vehicle), vehicle.suspension
    h, L, a = vehicle.cg.z, vehicle.geometry.wheelbase, vehicle.cg.x
    moment, stiffness = 0.0, -c.m_sprung * G * (h - roll_axis_height(vehicle))
    for axle, share, (ks, kt_axle) in zip((s.front, s.rear), ((L - a) / L, a / L), axle_roll_rates(vehicle)):
        fs = c.m_sprung * share  # the axle's sprung lateral force per unit ay
        moment = moment + fs * (h - axle.roll_centre_height) + ks * fs * axle.roll_centre_height / (ks + kt_axle)
        stiffness = stiffness + ks * kt_axle / (ks + kt_axle)
    return moment / stiffness


def axle_roll_rates(vehicle) -> tuple[tuple[float, float], tuple[float, float]]:
    """Front and rear (suspension, tyres) roll rates [N m/rad]: each axle's springs (k t^2 / 2) and
    anti-roll bar, and its tyres (k_t t^2 / 2)."""
    s, kt, g = vehicle.suspension, vehicle.tyre.vertical_stiffness, vehicle.geometry
    return tuple((axle.spring_rate * t * t / 2.0 + axle.anti_roll_bar, kt * t * t / 2.0)
                 for axle, t in ((s.front, g.track_front), (s.rear, g.track_rear)))


def roll_stiffness(vehicle) -> tuple[float, float]:
    """Front and rear roll stiffness [N m/rad]: each axle's suspension in series with its tyres
    (``axle_roll_rates``)."""
    (sf, tf), (sr, tr) = axle_roll_rates(vehicle)
    return 1.0 / (1.0 / sf + 1.0 / tf), 1.0 / (1.0 / sr + 1.0 / tr)


def roll_share_front(vehicle) -> float:
    """The front axle's share of the lateral load transfer in steady cornering (gravity's roll moment
    aside), Milliken RCVD eq. 18.4 with the axle shares of the lateral force b / L and a / L: geometric
    ``(b / L) h_rc,f`` plus elastic ``(h - h_ra) K_f / (K_f + K_r)``, over the CG height h. With the roll
    centres at the ground it is the front's share of the roll stiffness."""
    kf, kr = roll_stiffness(vehicle)
    L, a, h = vehicle.geometry.wheelbase, vehicle.cg.x, vehicle.cg.z
    geometric = (L - a) / L * vehicle.suspension.front.roll_centre_height
    return (geometric + (h - roll_axis_height(vehicle)) * kf / (kf + kr)) / h


@ti.func
def tyre_load(rp: ti.template(), zu, vzu, zr, zr_dot):
    """Tyre vertical force (vec4, >= 0) and contact flags (vec4 of 0/1) at the current state."""
    deflection = rp.static_tyre_load / rp.tyre_rate + zr - zu
    f = rp.static_tyre_load + rp.tyre_rate * (zr - zu) + rp.tyre_damping * (zr_dot - vzu)
    on = (deflection > 0.0) & (f > 0.0)
    return ti.select(on, f, 0.0), ti.select(on, 1.0, 0.0)


@ti.func
def link_forces(rp: ti.template(), fy_body, share):
    """Vertical force of each wheel's links on the wheel (vec4, up +): the geometric load transfer of
    its sprung lateral force ``share Fy_i`` through the roll centre, +-2 share Fy_i h_rc / t."""
    return rp.link_factor * (share * fy_body)


@ti.func
def anti_forces(cp: ti.template(), rp: ti.template(), fx_body, share):
    """Vertical force of each wheel's side-view links on the wheel (vec4, up +): the front wheels'
    braking and the rear wheels' drive forces, ``anti_factor x share Fx``."""
    f = share * fx_body
    return rp.anti_factor * ti.select(cp.corner_x > 0.0, ti.min(f, 0.0), ti.max(f, 0.0))


@ti.func
def body_forces(cp: ti.template(), rp: ti.template(), fx_tot, fy_body, f_link, f_anti, drag, df_front, df_rear,
                fuel_burnt, m_sprung, mass):
    """External generalised forces on the body (heave force, roll moment, pitch moment) other than
    springs, dampers and gravity, which the static preload balances: the sprung lateral forces at the
    roll centres, the links' vertical forces on the wheels reacting on the body (``f_link`` at each
    axle's roll centre, ``f_anti`` at the wheel's corner), drag and downforce."""
    share = m_sprung / mass  # the part of the tyre forces that accelerates the sprung mass
    f_lx = share * fx_tot + drag  # drag acts on the body directly, at the CG height
    a = cp.corner_x[0]
    b = -cp.corner_x[2]
    f_v = f_link + f_anti
    return ti.Vector([-(df_front + df_rear) + fuel_burnt * G - f_v.sum(),
                      share * (fy_body * (cp.cg_height - rp.roll_centre_height)).sum() - (cp.corner_y * f_anti).sum(),
                      -cp.cg_height * f_lx + a * df_front - b * df_rear + (cp.corner_x * f_v).sum()])


@ti.func
def wheel_steer(cp: ti.template(), rp: ti.template(), rs: ti.template()):
    """Each wheel's steer from the suspension (vec4, rad, to the left +): toe, roll steer and bump steer
    (its compression at the start of the step)."""
    return rp.toe + rp.roll_steer * rs.roll + rp.bump_steer * compression(cp, rs)


@ti.func
def compression(cp: ti.template(), rs: ti.template()):
    """Each corner's suspension compression (vec4, m): wheel centre up relative to the body corner."""
    return rs.zu - (rs.z + cp.corner_y * rs.roll - cp.corner_x * rs.pitch)


@ti.func
def inclination(cp: ti.template(), rp: ti.template(), rs: ti.template()):
    """Each wheel's inclination to the road (vec4, rad, top leaning to the car's left +): its camber
    (top out +) at static ride height plus ``camber_bump`` x the axle's mean suspension compression,
    turned into the car's frame (a right wheel's top out leans right), less ``camber_roll`` x the body
    roll (a roll to the right, left side up, leans the wheels right)."""
    return lean(rp, compression(cp, rs), rs.roll)


@ti.func
def lean(rp: ti.template(), d, roll):
    """Each wheel's inclination to the road (vec4, rad, top leaning to the car's left +) at suspension
    compressions d (vec4, m) and body roll ``roll`` (rad, left side up +): ``inclination`` of a state."""
    camber = rp.static_camber + rp.camber_bump * (0.5 * (d + _swap(d)))
    return ti.Vector([camber[0], -camber[1], camber[2], -camber[3]]) - rp.camber_roll * roll


@ti.func
def camber(cp: ti.template(), rp: ti.template(), rs: ti.template()):
    """Each wheel's camber to the road (vec4, rad, top of the wheel out +, negative = top in): its
    ``inclination`` in its own side's sense (the trace's ``camber_*``, computed only for a sample)."""
    g = inclination(cp, rp, rs)
    return ti.Vector([g[0], -g[1], g[2], -g[3]])


@ti.func
def _swap(v):
    """Each wheel's partner on its axle (FL <-> FR, RL <-> RR)."""
    return ti.Vector([v[1], v[0], v[3], v[2]])


@ti.func
def ride_step(cp: ti.template(), rp: ti.template(), rs: ti.template(), contact, zr, zr_dot, f_body, f_link, m_sprung,
              dt):
    """Advance body (z, roll, pitch) and wheels (zu) by dt under the external forces ``f_body`` on the
    body and ``f_link`` on the wheels.

    The implicit midpoint step is one linear solve, A dv = r dt, A = M + dt/2 C + dt^2/4 K. The wheels are
    eliminated by a Schur complement: their block is diagonal but for each axle's anti-roll bar (2 x 2
    blocks, inverted in closed form), leaving a 3 x 3 system for the body."""
    qb = ti.Vector([rs.z, rs.roll, rs.pitch])
    vb = ti.Vector([rs.vz, rs.roll_rate, rs.pitch_rate])
    h = cp.cg_height
    # gravity on a rolled body about its roll axis, on a pitched one about the ground: negative stiffness
    kg_roll = -m_sprung * G * (h - rp.roll_axis_height)
    kg = -m_sprung * G * h
    qb_mid = qb + 0.5 * dt * vb
    rb = f_body - ti.Vector([0.0, kg_roll * qb_mid[1], kg * qb_mid[2]])
    S = ti.Matrix([[m_sprung, 0.0, 0.0], [0.0, cp.roll_inertia + kg_roll * dt * dt / 4.0, 0.0],
                   [0.0, 0.0, cp.pitch_inertia + kg * dt * dt / 4.0]])
    # the four corners as vectors (they vectorise); J_i = (1, y_i, -x_i), so J_i . q = q0 + y_i q1 - x_i q2
    jy = cp.corner_y
    jx = -cp.corner_x
    zu_mid = rs.zu + 0.5 * dt * rs.vzu
    d_mid = zu_mid - (qb_mid[0] + jy * qb_mid[1] + jx * qb_mid[2])  # suspension compression
    f_susp = rp.spring_rate * d_mid + rp.damping * (rs.vzu - (vb[0] + jy * vb[1] + jx * vb[2])) + rp.bar_rate * (
        d_mid - _swap(d_mid))
    in_contact = contact > 0.5
    f_tyre = ti.select(in_contact, rp.tyre_rate * (zr - zu_mid) + rp.tyre_damping * (zr_dot - rs.vzu),
                       -rp.static_tyre_load)
    wt = ti.select(in_contact, rp.tyre_damping * dt / 2.0 + rp.tyre_rate * dt * dt / 4.0, 0.0)
    ru = -f_susp + f_tyre + f_link
    wv = rp.damping * dt / 2.0 + rp.spring_rate * dt * dt / 4.0
    wb = rp.bar_rate * dt * dt / 4.0
    # per axle: W = [[wv_l + wb, -wb], [-wb, wv_r + wb]] couples wheel and body corner, the wheel block
    # is A = diag(m_u + wt) + W; A^-1 = [[ai_d_l, ai_o], [ai_o, ai_d_r]] as vectors (diagonal, off-diagonal)
    wd = wv + wb
    a_d = rp.unsprung_mass + wt + wd
    det = a_d * _swap(a_d) - wb * wb
    ai_d = _swap(a_d) / det
    ai_o = wb / det
    # H = W A^-1 and G = W - H W, each 2 x 2 symmetric per axle (vectors of diagonal and off-diagonal)
    h_d = wd * ai_d - wb * ai_o
    h_o = wd * ai_o - wb * _swap(ai_d)  # H[i, partner]
    g_d = wd - (h_d * wd - h_o * wb)
    g_o = -wb - (-h_d * wb + h_o * _swap(wd))
    for w in ti.static(range(4)):  # the body's sums, corner by corner (their order is part of the result)
        rb += f_susp[w] * ti.Vector([1.0, jy[w], jx[w]])
    rb *= dt
    ru *= dt
    rhs = rb
    load = h_d * ru + h_o * _swap(ru)
    for w in ti.static(range(4)):
        J = ti.Vector([1.0, jy[w], jx[w]])
        S += g_d[w] * J.outer_product(J)
        rhs += load[w] * J
    if rp.bars != 0:  # the bars couple each corner with its partner across the axle (g_o = 0 without)
        for w in ti.static(range(4)):
            S += g_o[w] * ti.Vector([1.0, jy[w], jx[w]]).outer_product(ti.Vector([1.0, jy[w ^ 1], jx[w ^ 1]]))
    dvb = S.inverse() @ rhs
    jd = dvb[0] + jy * dvb[1] + jx * dvb[2]
    x = ru + wd * jd - wb * _swap(jd)  # ru + W J dvb
    dvu = ai_d * x + ai_o * _swap(x)
    qb += dt * (vb + 0.5 * dvb)
    vb += dvb
    rs.zu += dt * (rs.vzu + 0.5 * dvu)
    rs.vzu += dvu
    rs.z, rs.roll, rs.pitch = qb[0], qb[1], qb[2]
    rs.vz, rs.roll_rate, rs.pitch_rate = vb[0], vb[1], vb[2]
