"""Tyres: slip kinematics and the two force models, with combined slip and no low-speed singularity.

Slip is the *theoretical* slip of Pacejka (slip velocity over a rolling/sliding speed):
    sigma_x = (omega R - u) / D,   sigma_y = -v / D,   D = max(|omega R|, |u|, V_LOW)
With D = |u| this is the practical slip ratio kappa and tan(alpha); with D = |omega R| the
theoretical slip kappa/(1+kappa). Both stay bounded (|sigma_x| <= 1) and are finite at rest.
Combined slip uses the similarity method: the force magnitude follows the pure-slip curve at the
combined slip sigma = |(sigma_x, sigma_y)| and points along the slip vector.
"""

import taichi as ti

from .common import TO_DEG, V_LOW, atan, sincos

THESIS_PEAK_LOAD = 2.9405 / (2.0 * 0.0003)  # N, where the thesis's quadratic peak-force fit tops out


@ti.func
def slips(u, v, omega, radius):
    """Per wheel (vec4 each): u, v = contact-patch velocity in the wheel frame. Returns sigma_x, sigma_y."""
    wr = omega * radius
    d = ti.max(ti.max(ti.abs(wr), ti.abs(u)), V_LOW)
    return (wr - u) / d, -v / d


@ti.func
def thesis_shape(alpha_deg, sliding_ratio):
    """Erwood's normalised force vs slip angle (deg, >= 0; vec4), made continuous at 8.25 deg (MODEL.md)."""
    f = 0.25 * alpha_deg - 0.015625 * alpha_deg * alpha_deg
    return ti.select(alpha_deg > 8.25, ti.max(0.999 - 0.0181 * (alpha_deg - 8.25), sliding_ratio), f)


@ti.func
def thesis_peak(fz, tcc):
    """Peak force of the Hoosier R25B fit, scaled as a whole by TCC, held at its maximum above 4900 N."""
    f = ti.min(fz, THESIS_PEAK_LOAD)
    return tcc * (2.9405 * f - 0.0003 * f * f)


@ti.func
def magic(x, b, c, d, e):
    bx = b * x
    sn, _ = sincos(c * atan(bx - e * (bx - atan(bx))))
    return d * sn


@ti.func
def tyre_forces(sx, sy, fz, p: ti.template()):
    """Wheel-frame forces (vec4 fx, vec4 fy), the longitudinal secant stiffness dFx/dsigma_x (vec4) and
    the equivalent slip angle atan(|sigma|) in degrees (vec4), which the slip limiters watch.

    The four wheels are evaluated as vectors, branch-free (the tyre model is one switch per vehicle).
    Below sigma = 1e-4 the curves are linear to within 1e-8: their secant is used there, so the force
    direction stays defined at zero slip and one evaluation serves force and stiffness."""
    se = ti.max(ti.sqrt(sx * sx + sy * sy), 1e-4)
    alpha = atan(se)  # both models need it, and so do the slip limiters
    fx0 = ti.Vector([0.0, 0.0, 0.0, 0.0])
    fy0 = ti.Vector([0.0, 0.0, 0.0, 0.0])
    if p.tyre_model == 0:
        fx0 = thesis_peak(fz, p.tcc) * thesis_shape(alpha * TO_DEG, p.slide)
        fy0 = fx0
    else:
        dfz = (fz - p.fz0) / p.fz0
        scale = ti.max(1.0 + p.pload * dfz, 0.1) * fz * p.tcc
        fx0 = magic(se, p.b_x, p.c_x, p.mux * scale, p.e_x)
        fy0 = magic(alpha, p.b_y, p.c_y, p.muy * scale, p.e_y)
    return fx0 * sx / se, fy0 * sy / se, fx0 / se, alpha * TO_DEG
