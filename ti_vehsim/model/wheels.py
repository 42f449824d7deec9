"""Wheel spin: ``I dw/dt = T_drive - R Fx - T_friction`` at each wheel, with brakes and bearing friction
as Coulomb friction that can stop a wheel but never drive it backwards.

The stiff part of a wheel's spin is its slip velocity ``sl = omega R - u`` against the ground, driven by
the tyre's longitudinal stiffness. It is integrated linearly implicitly (secant stiffness of the tyre
curve) *relative to the ground's own change over the step* (u_new - u): a wheel that keeps a steady
slip while the car accelerates is an exact fixed point, so the effective wheel inertia carries no
O(dt) error (the coast-down test checks the closed form).

The differential couples the driven wheels after each has taken its step on its own (``couple``): an
open one through the carrier's inertia on their mean speed, a spool by locking them, a limited-slip one
(clutch pack, torque bias) by Coulomb friction between them, implicitly: locked while the torque
difference that holds them together is within the locking torque, else slipping at that torque.
"""

import taichi as ti

from .codes import Differential
from .declare import Group, host_vector, real, wheel_channel, wheels
from .tyre import slip_speed

PARAMS = Group("wheels", [
    real("inertia", "kg m^2", "spin inertia of one wheel (rim, tyre, hub, brake disc)"),
    real("bearing_friction", "N m", "Coulomb bearing friction torque of one wheel"),
    real("lsd_preload", "N m", "limited-slip differential: locking torque at zero input torque"),
    real("lsd_drive", "-", "limited-slip differential: locking torque per unit of input torque on drive"),
    real("lsd_coast", "-", "limited-slip differential: locking torque per unit of input torque on coast"),
])

STATE = Group("wheels", [
    wheels("omega", "rad/s", "wheel spin rate"),
    wheels("angle", "rad", "wheel rotation angle"),
])

TRACE = (
    wheel_channel("omega", "rad/s", "wheel spin rate", lambda s: s.wheels.omega),
    wheel_channel("spin", "rad", "wheel rotation angle", lambda s: s.wheels.angle),
)


def params(vehicle, scene) -> dict:
    d = vehicle.powertrain.differential
    drive, coast = d.locking_drive, d.locking_coast
    if d.type == "torque_bias":  # T_slow / T_fast <= TBR is a locking torque (TBR - 1) / (TBR + 1) x |T_in|
        drive = coast = (d.torque_bias_ratio - 1.0) / (d.torque_bias_ratio + 1.0)
    return {"inertia": vehicle.tyre.wheel_inertia, "bearing_friction": vehicle.tyre.bearing_friction,
            "lsd_preload": d.preload, "lsd_drive": drive, "lsd_coast": coast}


def initial_state(vehicle, scene) -> dict:
    omega = scene.manoeuvre.initial_speed / vehicle.tyre.loaded_radius
    return {"omega": host_vector(omega, omega, omega, omega)}


@ti.func
def gain(omega, u_w, kx, inertia, radius, dt):
    """How much each rolling wheel's new speed moves per unit of extra torque over the step
    [rad/s per N m]: dt / (I (1 + eps)), the implicit tyre's stiffness eps included."""
    d = slip_speed(omega, u_w, radius)
    return dt / (inertia * (1.0 + dt * radius * radius * kx / (d * inertia)))


@ti.func
def carrier_share(delta, g, driven, n, carrier_inertia, dt):
    """The driven wheels' speed change (vec4) once the carrier's inertia acts on their mean, for a change
    ``delta`` each would take on its own: equal torque to each driven wheel, tau = -(J / n) d(mean
    omega)/dt, solved implicitly with the wheels' responses ``g`` (Sherman-Morrison for the rank-one
    coupling). Linear in delta."""
    k = carrier_inertia / (n * dt)
    return delta - driven * (g * (k * delta.dot(driven) / n / (1.0 + k * g.dot(driven) / n)))


@ti.func
def _carrier(omega_free, omega_old, g, driven, n, carrier_inertia, w_old, dt):
    """The carrier's inertia on the mean driven-wheel speed, whose old value is ``w_old``
    (``carrier_share``)."""
    out = omega_free
    if carrier_inertia > 0.0:
        moved = w_old + carrier_share(omega_free - w_old, g, driven, n, carrier_inertia, dt)
        # a wheel the carrier's reaction would turn backwards stops instead (as under friction)
        out = ti.select(moved * omega_old < 0.0, 0.0, moved)
    return out


@ti.func
def _locked(omega_free, g, driven, carrier_inertia, w_old, dt):
    """The one speed of driven wheels locked together with the carrier:
    w = (sum w_free / g + J w_old / dt) / (sum 1 / g + J / dt)."""
    inv = driven / g
    return (omega_free.dot(inv) + carrier_inertia * w_old / dt) / (inv.sum() + carrier_inertia / dt)


@ti.func
def couple(wp: ti.template(), omega_free, omega_old, g, driven, n_driven, carrier_inertia, differential, t_in, dt):
    """Driven-wheel speeds after the differential (vec4). ``omega_free``: each wheel's speed after the
    step on its own (the drive split equally), ``g``: its gain (``gain``), ``carrier_inertia``: the
    engine and gearbox inertia on the carrier, ``I_e G^2`` (0 with the clutch open), ``t_in``: the
    input torque at the wheels (negative on the overrun).

    Open: the carrier's inertia on the mean speed only (``_carrier``). Spool: one speed (``_locked``).
    Limited slip (clutch pack or torque bias, one axle): Coulomb friction between the two wheels, of
    locking torque T_lock = preload + locking x |t_in| (the drive or the coast locking by the sign of
    t_in). If holding them together needs a torque difference |T_left - T_right| <= T_lock they turn as
    a spool; else the clutches slip at T_lock, passed from the faster to the slower wheel, and the
    carrier acts as in an open differential. Implicit: the locked state is judged at the end of the
    step, so it is stable at any dt; T_lock = 0 is the open and T_lock -> infinity the spool result."""
    w_old = omega_old.dot(driven) / n_driven
    out = omega_free
    if differential == Differential.spool:
        out = ti.select(driven > 0.5, _locked(omega_free, g, driven, carrier_inertia, w_old, dt), omega_free)
    elif differential >= Differential.clutch_pack:
        lock = wp.lsd_preload + ti.select(t_in >= 0.0, wp.lsd_drive, wp.lsd_coast) * ti.abs(t_in)
        side = driven * ti.Vector([1.0, -1.0, 1.0, -1.0])  # +1 left, -1 right
        w = _locked(omega_free, g, driven, carrier_inertia, w_old, dt)
        need = (side * (w - omega_free) / g).sum()  # T_left - T_right that holds the wheels together
        if ti.abs(need) <= lock:
            out = ti.select(driven > 0.5, w, omega_free)
        else:
            tau = 0.5 * ti.select(need > 0.0, lock, -lock)
            out = _carrier(omega_free + side * (g * tau), omega_old, g, driven, n_driven, carrier_inertia, w_old, dt)
    else:
        out = _carrier(omega_free, omega_old, g, driven, n_driven, carrier_inertia, w_old, dt)
    return out


@ti.func
def spin_step(omega, u_w, u_new, kx, fx_w, t_drive, t_friction, inertia, radius, dt):
    """New spin rates (vec4) after dt: u_w / u_new = contact-patch speed along each wheel at the start /
    end of the step, kx = the tyre's longitudinal secant stiffness, inertia = each wheel's effective
    spin inertia. The four wheels as vectors, branch-free (selects), so they vectorise."""
    R = radius
    d = slip_speed(omega, u_w, R)
    eps = dt * R * R * kx / (d * inertia)  # dt |d(dsl/dt)/d(sl)|, secant
    f_free = R * (t_drive - R * fx_w) / inertia
    dsl_fric = dt * R * t_friction / inertia
    sl = omega * R - u_w
    du = u_new - u_w
    # a turning wheel: friction opposes its spin; it stops rather than reverse
    sgn = ti.select(omega > 0.0, 1.0, -1.0)
    rolling = (u_new + sl + (dt * f_free - sgn * dsl_fric - du) / (1.0 + eps)) / R
    rolling = ti.select(rolling * sgn <= 0.0, 0.0, rolling)
    # a stopped wheel breaks away once the torque on it beats the friction (static friction: torques at
    # the start of the step), then turns the way that torque pushes, friction against it
    sgn0 = ti.select(f_free > 0.0, 1.0, -1.0)
    away = (u_new + sl + (dt * f_free - sgn0 * dsl_fric - du) / (1.0 + eps)) / R
    away = ti.select(away * sgn0 <= 0.0, 0.0, away)
    stopped = ti.select(dt * ti.abs(f_free) > dsl_fric, away, 0.0)
    return ti.select(omega != 0.0, rolling, stopped)


@ti.func
def coast_speeds(omega, u_w, u_new, fx_w, t_rest, inertia, radius, g, driven, n_driven, carrier_inertia, dt):
    """The rolling wheels' speeds at the end of the step with neither drive nor brake (vec4): ``spin_step``'s
    rolling branch (``t_rest``: bearing friction and rolling resistance, against the spin), then the
    carrier's inertia on the driven wheels. An extra torque T on the wheels adds ``pedal_response(g T)``."""
    sgn = ti.select(omega > 0.0, 1.0, -1.0)
    du = (u_new - u_w) / radius
    free = omega + du + g * (-radius * fx_w - sgn * t_rest - inertia * du / dt)
    out = free
    if carrier_inertia > 0.0:
        w_old = omega.dot(driven) / n_driven
        out = w_old + carrier_share(free - w_old, g, driven, n_driven, carrier_inertia, dt)
    return out


@ti.func
def pedal_response(delta, g, driven, n_driven, carrier_inertia, dt):
    """How the wheels' speeds at the end of the step move (vec4) for a change ``delta`` of their free
    speeds (an extra torque T: delta = g T): the driven ones share the carrier's inertia."""
    out = delta
    if carrier_inertia > 0.0:
        out = carrier_share(delta, g, driven, n_driven, carrier_inertia, dt)
    return out
