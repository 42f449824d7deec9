"""Tyres: contact-patch kinematics, slip, and the two force models, with combined slip and no
low-speed singularity.

Slip is the *theoretical* slip of Pacejka (slip velocity over a rolling/sliding speed):
    sigma_x = (omega R - u) / D,   sigma_y = -v / D,   D = max(|omega R|, |u|, V_LOW)
With D = |u| this is the practical slip ratio kappa and tan(alpha); with D = |omega R| the
theoretical slip kappa/(1+kappa). Both stay bounded (|sigma_x| <= 1) and are finite at rest.
Combined slip uses the similarity method: the force magnitude follows the pure-slip curve at the
combined slip sigma = |(sigma_x, sigma_y)| and points along the slip vector. Two force models:

* ``thesis_hoosier``: Erwood's Hoosier R25B fit, peak force ``TCC (2.9405 Fz - 0.0003 Fz^2)`` and
  normalised force ``0.25 a - 0.015625 a^2`` (a = atan(sigma) in degrees) to 8.25 deg, then
  ``0.999 - 0.0181 (a - 8.25)`` down to ``sliding_ratio``;
* ``magic_formula``: ``D sin(C atan(B x - E (B x - atan(B x))))``, x = sigma (longitudinal) or
  atan(sigma) (lateral), ``D = mu (1 + p_load (Fz - Fz0)/Fz0) Fz TCC``.

Rolling resistance: a moment ``R Fz (c0 + c2 u^2)`` about the axle.

Relaxation (optional, ``relaxation_length`` > 0): the lateral slip the force model sees follows the
kinematic one with a first-order lag in distance rolled, ``d sigma_y/dt = (|u| / L)(sigma_y,ss -
sigma_y)`` (Pacejka, *Tyre and Vehicle Dynamics*, ch. 7, the single-contact-point transient model),
integrated exactly for the kinematic slip going linearly from the step's start to its end (``relax``).

Camber (optional, ``camber_stiffness`` or ``camber_grip_loss`` > 0): a wheel inclined by gamma to the
road pushes towards the side its top leans to, ``Fy += k_gamma Fz gamma`` (the Magic Formula's
vertical shift S_Vy = p_Vy3 Fz gamma, Pacejka ch. 4.3.2), and its lateral force is scaled by
``1 - p gamma^2`` (the Magic Formula's D_y (1 - p_Dy3 gamma^2)); ``camber_terms``.
"""

import taichi as ti

from .codes import TyreModel, code
from .declare import Group, integer, real, wheel_channel, wheels
from .maths import TO_DEG, V_LOW, atan, sincos

THESIS_PEAK_LOAD = 2.9405 / (2.0 * 0.0003)  # N, where the thesis's quadratic peak-force fit tops out

PARAMS = Group("tyre", [
    integer("model", "-", "TyreModel: thesis_hoosier or magic_formula"),
    real("radius", "m", "loaded rolling radius"),
    real("grip_scale", "-", "tyre correction constant (TCC): scales the force model's grip"),
    real("sliding_ratio", "-", "thesis fit: floor of the normalised force at large slip"),
    real("mu_x", "-", "Magic Formula: peak longitudinal friction coefficient at the nominal load"),
    real("mu_y", "-", "Magic Formula: peak lateral friction coefficient at the nominal load"),
    real("load_sensitivity", "-", "Magic Formula: d(mu)/mu per unit (Fz - Fz0)/Fz0"),
    real("nominal_load", "N", "Magic Formula: nominal load Fz0"),
    real("b_x", "-", "Magic Formula longitudinal stiffness factor B"),
    real("c_x", "-", "Magic Formula longitudinal shape factor C"),
    real("e_x", "-", "Magic Formula longitudinal curvature factor E"),
    real("b_y", "-", "Magic Formula lateral stiffness factor B"),
    real("c_y", "-", "Magic Formula lateral shape factor C"),
    real("e_y", "-", "Magic Formula lateral curvature factor E"),
    real("rolling_resistance", "-", "rolling resistance force / tyre load at low speed (c0)"),
    real("rolling_resistance_speed", "s^2/m^2", "speed term c2 of the coefficient c0 + c2 v^2"),
    real("relaxation_length", "m", "lateral relaxation length (0: no lag)"),
    real("camber_stiffness", "1/rad", "camber thrust per unit load per radian of inclination"),
    real("camber_grip_loss", "1/rad^2", "lateral force scaled by 1 - this x inclination^2"),
])

STATE = Group("tyre", [
    wheels("load", "N", "tyre vertical load"),
    wheels("fx", "N", "longitudinal tyre force in the wheel frame"),
    wheels("fy", "N", "lateral tyre force in the wheel frame"),
    wheels("slip_ratio", "-", "longitudinal (theoretical) slip"),
    wheels("slip_tan", "-", "tan(slip angle) = -v / max(|u|, 1 m/s)"),
    wheels("slip_y", "-", "lateral slip the tyre carries, lagged by the relaxation length"),
])

TRACE = (
    wheel_channel("fz", "N", "tyre vertical load", lambda s: s.tyre.load),
    wheel_channel("fx", "N", "longitudinal tyre force (wheel frame)", lambda s: s.tyre.fx),
    wheel_channel("fy", "N", "lateral tyre force (wheel frame)", lambda s: s.tyre.fy),
    wheel_channel("slip_angle", "rad", "slip angle", lambda s: atan(s.tyre.slip_tan)),
    wheel_channel("slip_ratio", "-", "longitudinal slip", lambda s: s.tyre.slip_ratio),
)


def params(vehicle, scene) -> dict:
    t = vehicle.tyre
    mf = t.model == "magic_formula"
    return {
        "model": code(TyreModel, t.model), "radius": t.loaded_radius, "grip_scale": t.tcc,
        "sliding_ratio": 0.7 if mf else t.sliding_ratio,  # the thesis fit only (unused by MF)
        "mu_x": t.mu_x if mf else 1.0, "mu_y": t.mu_y if mf else 1.0,
        "load_sensitivity": t.load_sensitivity if mf else 0.0, "nominal_load": t.nominal_load if mf else 1000.0,
        "b_x": t.b_x if mf else 1.0, "c_x": t.c_x if mf else 1.0, "e_x": t.e_x if mf else 0.0,
        "b_y": t.b_y if mf else 1.0, "c_y": t.c_y if mf else 1.0, "e_y": t.e_y if mf else 0.0,
        "rolling_resistance": t.rolling_resistance, "rolling_resistance_speed": t.rolling_resistance_speed,
        "relaxation_length": t.relaxation_length, "camber_stiffness": t.camber_stiffness,
        "camber_grip_loss": t.camber_grip_loss,
    }


def grip_line(vehicle) -> tuple[float, float, float, float]:
    """Peak friction coefficient as a line in tyre load, mu(Fz) = mu0 + mu1 Fz, longitudinal and
    lateral: the point-mass envelope of the driver's speed plan."""
    t = vehicle.tyre
    if t.model == "magic_formula":
        p, fz0 = t.load_sensitivity, t.nominal_load
        return (t.mu_x * t.tcc * (1 - p), t.mu_x * t.tcc * p / fz0, t.mu_y * t.tcc * (1 - p), t.mu_y * t.tcc * p / fz0)
    return (2.9405 * t.tcc, -0.0003 * t.tcc, 2.9405 * t.tcc, -0.0003 * t.tcc)


@ti.func
def wheel_velocities(cp: ti.template(), vx, vy, yaw_rate, steer, extra, per_wheel):
    """Contact-patch velocity (u, v) of each wheel in its own frame, and the wheel frames' cos/sin (vec4
    each): ``patch_velocities`` in the ``wheel_frames`` of this steer."""
    cs_w, sn_w = wheel_frames(steer, extra, per_wheel)
    u, v = patch_velocities(cp, vx, vy, yaw_rate, cs_w, sn_w)
    return u, v, cs_w, sn_w


@ti.func
def wheel_frames(steer, extra, per_wheel):
    """The wheel frames' cos/sin (vec4 each). The fronts steer by ``steer``; with ``per_wheel`` (a
    runtime switch) every wheel also by its own ``extra`` angle (vec4: toe, roll and bump steer), else
    the rears run straight."""
    s_st, c_st = sincos(steer)
    cs_w = ti.Vector([c_st, c_st, 1.0, 1.0])
    sn_w = ti.Vector([s_st, s_st, 0.0, 0.0])
    if per_wheel != 0:
        for w in ti.static(range(4)):
            sn, cs = sincos(extra[w] + (steer if w < 2 else 0.0))
            cs_w[w] = cs
            sn_w[w] = sn
    return cs_w, sn_w


@ti.func
def turned(cs_w, sn_w, delta):
    """The wheel frames (cos/sin, vec4 each) with the fronts steered on by ``delta`` (the rears as they
    are): one sine and cosine however many wheels steer."""
    sd, cd = sincos(delta)
    c = ti.Vector([cd, cd, 1.0, 1.0])
    sn = ti.Vector([sd, sd, 0.0, 0.0])
    return cs_w * c - sn_w * sn, sn_w * c + cs_w * sn


@ti.func
def patch_velocities(cp: ti.template(), vx, vy, yaw_rate, cs_w, sn_w):
    """Contact-patch velocity (u, v) of each wheel in its own frame (cos/sin cs_w, sn_w) from the body's
    planar motion."""
    u_b = vx - yaw_rate * cp.corner_y
    v_b = vy + yaw_rate * cp.corner_x
    return u_b * cs_w + v_b * sn_w, -u_b * sn_w + v_b * cs_w


@ti.func
def to_body(fx_w, fy_w, cs_w, sn_w):
    """Wheel-frame tyre forces into the body frame."""
    return fx_w * cs_w - fy_w * sn_w, fx_w * sn_w + fy_w * cs_w


@ti.func
def rolling_resistance(tp: ti.template(), fz, u):
    """Rolling resistance as a moment about each wheel's axle, ``R Fz (c0 + c2 u^2)`` (vec4): the wheel
    solve applies it like bearing friction, so it resists the rolling and the tyre's longitudinal
    force carries it to the car."""
    return tp.radius * fz * (tp.rolling_resistance + tp.rolling_resistance_speed * u * u)


@ti.func
def scrub(fy_w, cs_w, sn_w, vx, vy):
    """The lateral tyre forces' component against the car's velocity [N] (cornering drag: the steered
    wheels' forces point back, and a car with sideslip has its lateral force partly behind it)."""
    speed = ti.max(ti.sqrt(vx * vx + vy * vy), 1.0)
    return -((-fy_w * sn_w).sum() * vx + (fy_w * cs_w).sum() * vy) / speed


@ti.func
def slip_speed(omega, u, radius):
    """The speed each wheel's slips are measured against (vec4): D = max(|omega R|, |u|, V_LOW)."""
    return ti.max(ti.max(ti.abs(omega * radius), ti.abs(u)), V_LOW)


@ti.func
def slips(u, v, omega, radius):
    """Per wheel (vec4 each): u, v = contact-patch velocity in the wheel frame. Returns sigma_x, sigma_y."""
    d = slip_speed(omega, u, radius)
    return (omega * radius - u) / d, -v / d


@ti.func
def relax(lagged, start, end, u, length, dt):
    """The lagged lateral slip after dt (vec4), and how much it moves per unit of ``end``:
    ``d sigma/dt = (|u| / length)(steady - sigma)`` solved exactly with the steady slip going linearly
    from ``start`` to ``end`` over the step, x = |u| dt / length:
    ``sigma_1 = end + (sigma - start) exp(-x) - (end - start)(1 - exp(-x)) / x``.
    Stable, without overshoot, at any dt and speed; a step in slip at constant speed gives
    ``1 - exp(-V t / length)`` at every step whatever dt, and a ramp its exact response too."""
    x = ti.abs(u) * (dt / length)
    e = ti.exp(-x)
    # (1 - e^-x) / x, by its series where the difference would cancel
    frac = ti.select(x < 1e-2, 1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x / 120.0))),
                     (1.0 - e) / ti.max(x, 1e-2))
    return end + (lagged - start) * e - (end - start) * frac, 1.0 - frac


@ti.func
def camber_terms(tp: ti.template(), fz, gamma):
    """The camber terms at load fz and inclination gamma (to the road, top leaning to the wheel's +y):
    the factor on the slip force, 1 - p gamma^2, and the camber thrust k Fz gamma (towards the side the
    top leans to); the lateral force is ``Fy grip + thrust``, so its slip stiffnesses scale by grip."""
    return 1.0 - tp.camber_grip_loss * gamma * gamma, tp.camber_stiffness * fz * gamma


@ti.func
def thesis_shape(alpha_deg, sliding_ratio):
    """Erwood's normalised force vs slip angle (deg, >= 0; vec4), made continuous at 8.25 deg (MODEL.md),
    and its slope per degree."""
    f = 0.25 * alpha_deg - 0.015625 * alpha_deg * alpha_deg
    tail = 0.999 - 0.0181 * (alpha_deg - 8.25)
    above = alpha_deg > 8.25
    return (ti.select(above, ti.max(tail, sliding_ratio), f),
            ti.select(above, ti.select(tail > sliding_ratio, -0.0181, 0.0), 0.25 - 0.03125 * alpha_deg))


@ti.func
def thesis_peak(fz, grip_scale):
    """Peak force of the Hoosier R25B fit, scaled as a whole by TCC, held at its maximum above 4900 N."""
    f = ti.min(fz, THESIS_PEAK_LOAD)
    return grip_scale * (2.9405 * f - 0.0003 * f * f)


@ti.func
def magic(x, b, c, d, e):
    """The Magic Formula ``D sin(C atan(B x - E (B x - atan(B x))))``, and the numerator and denominator
    of its slope d/dx, ``D C B cos(..) (1 + (1 - E) B^2 x^2) / ((1 + B^2 x^2)(1 + psi^2))`` (psi the
    argument of the outer atan): a caller with a chain-rule factor divides once."""
    bx = b * x
    psi = bx - e * (bx - atan(bx))
    sn, cs = sincos(c * atan(psi))
    return d * sn, d * cs * c * b * (1.0 + (1.0 - e) * bx * bx), (1.0 + bx * bx) * (1.0 + psi * psi)


@ti.func
def forces(tp: ti.template(), sx, sy, fz):
    """Wheel-frame forces (vec4 fx, vec4 fy), the secant stiffnesses dFx/dsigma_x and dFy/dsigma_y (vec4
    each: the force over the slip, at the combined slip), and the lateral force's tangent dFy/dsigma_y at
    fixed sigma_x (vec4).

    The secants are what the implicit steps lean on (positive, so no step they damp can overshoot);
    the tangent is how the lateral force really changes with its slip, which the trapezoid on the
    chassis needs: at the limit the force barely grows with slip, and its secant would have it grow
    in proportion (a first-order error in the step, largest where the slip moves fastest). With
    Fy = F0(sigma) sigma_y / sigma, dFy/dsigma_y = F0'(sigma) c^2 + (F0 / sigma)(1 - c^2),
    c = sigma_y / sigma.

    The four wheels are evaluated as vectors, branch-free (the tyre model is one switch per vehicle).
    Below sigma = 1e-4 the curves are linear to within 1e-8: their secant is used there, so the force
    direction stays defined at zero slip and one evaluation serves force and stiffness."""
    se = ti.max(ti.sqrt(sx * sx + sy * sy), 1e-4)
    alpha = atan(se)  # both models need it
    fx0 = ti.Vector([0.0, 0.0, 0.0, 0.0])
    fy0 = ti.Vector([0.0, 0.0, 0.0, 0.0])
    dfy0 = ti.Vector([0.0, 0.0, 0.0, 0.0])  # dF0y/dsigma (d alpha / d sigma = 1 / (1 + sigma^2))
    if tp.model == TyreModel.thesis_hoosier:
        peak = thesis_peak(fz, tp.grip_scale)
        shape, slope = thesis_shape(alpha * TO_DEG, tp.sliding_ratio)
        fx0 = peak * shape
        fy0 = fx0
        dfy0 = peak * slope * TO_DEG / (1.0 + se * se)
    else:
        dfz = (fz - tp.nominal_load) / tp.nominal_load
        scale = ti.max(1.0 + tp.load_sensitivity * dfz, 0.1) * fz * tp.grip_scale
        fx0, _n, _d = magic(se, tp.b_x, tp.c_x, tp.mu_x * scale, tp.e_x)
        fy0, num, den = magic(alpha, tp.b_y, tp.c_y, tp.mu_y * scale, tp.e_y)
        dfy0 = num / (den * (1.0 + se * se))
    inv = 1.0 / se  # one division for the direction and both secants
    c = sy * inv
    ky = fy0 * inv
    kx = fx0 * inv
    return kx * sx, ky * sy, kx, ky, dfy0 * (c * c) + ky * (1.0 - c * c)
