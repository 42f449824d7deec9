"""Ride: sprung-mass heave/roll/pitch and four quarter-cars, integrated by the implicit midpoint rule.

Coordinates are displacements from the static equilibrium (spring perches set so the car sits at its
design ride height): body q_b = (z, roll, pitch), wheel centres zu_i. Corner i of the body moves by
zc_i = J_i . q_b with J_i = (1, y_i, -x_i) (x_i, y_i: corner position from the CG; small angles).
Suspension (spring + damper between body corner and wheel) and tyre (spring + damper between wheel and
road, only while in contact: a tyre never pulls, Fz >= 0) are linear, so one step of the implicit
midpoint rule is a linear solve; the four wheels are eliminated (Schur complement) leaving a 3x3
system for the body. The rule is A-stable, second order, and conserves the energy of the undamped
linear system exactly, so the 20-28 kN s/m dampers of the thesis car on 8 kg wheels are no limit on dt.
"""

import taichi as ti

from .common import G


@ti.func
def tyre_load(p: ti.template(), zu, vzu, zr, zr_dot):
    """Tyre vertical force (vec4, >= 0) and contact flags (vec4 of 0/1) at the current state."""
    deflection = p.ft0 / p.kt + zr - zu
    f = p.ft0 + p.kt * (zr - zu) + p.ct * (zr_dot - vzu)
    on = (deflection > 0.0) & (f > 0.0)
    return ti.select(on, f, 0.0), ti.select(on, 1.0, 0.0)


@ti.func
def ride_step(p: ti.template(), s: ti.template(), contact, zr, zr_dot, f_body, m_sprung, dt):
    """Advance body (z, roll, pitch) and wheels (zu) by dt. ``f_body`` = external generalised forces on
    the body (heave force, roll moment, pitch moment) other than springs, dampers and gravity, which
    the static preload balances. Returns the updated state."""
    qb = ti.Vector([s.z, s.roll, s.pitch])
    vb = ti.Vector([s.vz, s.roll_rate, s.pitch_rate])
    h = p.cg_h
    # gravity on a rolled/pitched body about the ground (roll centre at ground): negative stiffness
    kg = -m_sprung * G * h
    qb_mid = qb + 0.5 * dt * vb
    rb = f_body - ti.Vector([0.0, kg * qb_mid[1], kg * qb_mid[2]])
    S = ti.Matrix([[m_sprung, 0.0, 0.0], [0.0, p.ix + kg * dt * dt / 4.0, 0.0], [0.0, 0.0, p.iy + kg * dt * dt / 4.0]])
    # the four corners as vectors (they vectorise); J_i = (1, y_i, -x_i), so J_i . q = q0 + y_i q1 - x_i q2
    jy = p.yc
    jx = -p.xc
    zu_mid = s.zu + 0.5 * dt * s.vzu
    f_susp = p.ks * (zu_mid - (qb_mid[0] + jy * qb_mid[1] + jx * qb_mid[2])) + p.cs * (
        s.vzu - (vb[0] + jy * vb[1] + jx * vb[2]))
    in_contact = contact > 0.5
    f_tyre = ti.select(in_contact, p.kt * (zr - zu_mid) + p.ct * (zr_dot - s.vzu), -p.ft0)
    wt = ti.select(in_contact, p.ct * dt / 2.0 + p.kt * dt * dt / 4.0, 0.0)
    ru = -f_susp + f_tyre
    wv = p.cs * dt / 2.0 + p.ks * dt * dt / 4.0
    a_uu = p.m_u + wv + wt
    for w in ti.static(range(4)):  # the body's sums, corner by corner (their order is part of the result)
        rb += f_susp[w] * ti.Vector([1.0, jy[w], jx[w]])
    rb *= dt
    ru *= dt
    rhs = rb
    coef = wv * (1.0 - wv / a_uu)
    load = wv * ru / a_uu
    for w in ti.static(range(4)):
        J = ti.Vector([1.0, jy[w], jx[w]])
        S += coef[w] * J.outer_product(J)
        rhs += load[w] * J
    dvb = S.inverse() @ rhs
    dvu = (ru + wv * (dvb[0] + jy * dvb[1] + jx * dvb[2])) / a_uu
    qb += dt * (vb + 0.5 * dvb)
    vb += dvb
    s.zu += dt * (s.vzu + 0.5 * dvu)
    s.vzu += dvu
    s.z, s.roll, s.pitch = qb[0], qb[1], qb[2]
    s.vz, s.roll_rate, s.pitch_rate = vb[0], vb[1], vb[2]
