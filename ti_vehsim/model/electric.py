"""Electric drive (``powertrain.type: electric``): traction motors, a fixed reduction, the accumulator,
the rules' power cap, regenerative braking with the brake blend, and yaw-rate torque vectoring.

Each motor has the envelope ``T(w) = T_peak`` up to the base speed ``w_b = P / T_peak``, ``P / w`` above
it and nothing at ``w_max``; it turns at ``G`` times its wheel's speed (``layout: per_wheel``, one motor
per driven wheel, no differential) or at ``G`` times the mean driven-wheel speed (``layout: axle``, one
motor through the vehicle's differential, its rotor inertia ``I_r G^2`` on the carrier as an engine's).
The throttle asks for its share of the envelope; torque vectoring then moves torque across each driven
axle. Electrical power at the terminals is ``T w / eta_m`` motoring and ``T w eta_m`` generating; the
motoring torques are scaled down together until it is within the discharge limit: the power cap, and
the voltage floor ``V = V_oc - I R >= V_min``, i.e. ``P <= V_min (V_oc - V_min) / R``.

Braking: the brake pedal's torque at each wheel (the brake bias's split) is taken by that wheel's motor
first (``regen``: its torque limit, faded out below ``min_speed``, and the charging power limit), the
friction brake gives the rest, so the split between the axles is the bias whatever regenerates.

Accumulator: energy-based state of charge, open-circuit voltage linear in it, series resistance R. For a
terminal power P the current is ``I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R)``; the cells give ``V_oc I``
(``P`` plus the ``I^2 R`` loss), which the state of charge loses, ``d soc = -V_oc I dt / E_cap``.

A combustion vehicle has ``on = 0`` here: the step reads nothing of this group (runtime branches).
"""

import math

import numpy as np
import taichi as ti

from .declare import Group, channel, integer, real, wheel_channel, wheels
from .maths import G, V_LOW, clamp, kahan
from .powertrain import DRIVEN

KWH = 3.6e6  # J

PARAMS = Group("electric", [
    integer("on", "-", "1: electric powertrain (the rest of this group is read only then)"),
    integer("per_wheel", "-", "1: one motor per driven wheel; 0: one motor through the differential"),
    real("n_motors", "-", "number of motors"),
    real("peak_torque", "N m", "peak torque of one motor"),
    real("base_speed", "rad/s", "end of the constant-torque range"),
    real("motor_power", "W", "peak power of one motor"),
    real("max_speed", "rad/s", "no torque at or above this motor speed"),
    real("motor_efficiency", "-", "motor and inverter efficiency, terminals to shaft"),
    real("reduction", "-", "fixed reduction, motor to wheel"),
    real("gear_efficiency", "-", "efficiency of the reduction"),
    wheels("rotor_inertia", "kg m^2", "rotor inertia each wheel carries (per-wheel motors: I_r G^2)"),
    real("power_cap", "W", "largest power drawn from the accumulator"),
    real("capacity", "J", "accumulator energy"),
    real("initial_soc", "-", "state of charge at the start"),
    real("voltage_full", "V", "open-circuit voltage at full charge"),
    real("voltage_empty", "V", "open-circuit voltage at zero charge"),
    real("resistance", "ohm", "accumulator series resistance"),
    real("min_voltage", "V", "terminal voltage floor"),
    real("regen_torque", "N m", "largest regenerating torque of one motor (0: no regeneration)"),
    real("regen_power", "W", "largest charging power at the accumulator"),
    real("regen_min_speed", "m/s", "regeneration fades out linearly below this wheel speed"),
    integer("tv_on", "-", "1: yaw-rate torque vectoring"),
    real("tv_gain", "N m s/rad", "yaw moment per unit yaw-rate error"),
    real("tv_max_moment", "N m", "largest yaw moment asked for"),
    real("tv_understeer", "rad s^2/m", "understeer gradient of the reference single-track model"),
    real("tv_mu", "-", "the reference yaw rate is capped at mu g / v"),
])

STATE = Group("electric", [
    real("soc", "-", "state of charge"),
    real("soc_carry", "-", "rounding error of the state of charge (compensated summation)"),
    real("energy_out", "J", "energy discharged at the accumulator terminals"),
    real("energy_out_carry", "J", "rounding error of that sum"),
    real("energy_in", "J", "energy charged at the terminals (regeneration)"),
    real("energy_in_carry", "J", "rounding error of that sum"),
    real("power", "W", "power at the accumulator terminals (discharge +)"),
    real("voltage", "V", "accumulator terminal voltage"),
    wheels("wheel_torque", "N m", "the motors' torque at each wheel (regeneration negative)"),
])

TRACE = (
    channel("soc", "-", "accumulator state of charge (electric; 0 for combustion)", lambda s: s.electric.soc),
    channel("battery_power", "W", "power at the accumulator terminals, discharge + (electric)",
            lambda s: s.electric.power),
    channel("battery_voltage", "V", "accumulator terminal voltage (electric)", lambda s: s.electric.voltage),
    wheel_channel("motor_torque", "N m", "electric drive torque at the wheel, regeneration negative",
                  lambda s: s.electric.wheel_torque),
)

def params(vehicle, scene) -> dict:
    pt = vehicle.powertrain
    out = PARAMS.zeros()
    if pt.type != "electric":
        return out
    e = pt.electric
    m, acc = e.motor, e.accumulator
    driven = np.array(DRIVEN[pt.driven_axle], dtype=float)
    per_wheel = e.layout == "per_wheel"
    G_ = pt.final_drive
    out.update(
        on=1, per_wheel=int(per_wheel), n_motors=float(driven.sum()) if per_wheel else 1.0,
        peak_torque=m.peak_torque, base_speed=m.base_speed(), motor_power=m.peak_power(),
        max_speed=m.max_speed_rpm * math.pi / 30.0, motor_efficiency=m.efficiency, reduction=G_,
        gear_efficiency=pt.efficiency, rotor_inertia=driven * (m.inertia * G_ * G_ if per_wheel else 0.0),
        power_cap=np.minimum(e.power_cap, scene.manoeuvre.electric_power_limit or math.inf), capacity=acc.capacity_kwh * KWH, initial_soc=acc.initial_soc,
        voltage_full=acc.voltage_full, voltage_empty=acc.voltage_empty, resistance=acc.resistance,
        min_voltage=acc.min_voltage,
    )
    if e.regen is not None:
        out.update(regen_torque=e.regen.max_torque, regen_power=e.regen.max_power,
                   regen_min_speed=e.regen.min_speed)
    tv = e.torque_vectoring
    if tv is not None:
        out.update(tv_on=1, tv_gain=tv.gain, tv_max_moment=tv.max_yaw_moment,
                   tv_understeer=tv.reference_understeer_deg_per_g * math.pi / 180.0 / G, tv_mu=tv.reference_mu)
    return out


def initial_state(vehicle, scene) -> dict:
    pt = vehicle.powertrain
    if pt.type != "electric":
        return {}
    acc = pt.electric.accumulator
    return {"soc": acc.initial_soc,
            "voltage": acc.voltage_empty + (acc.voltage_full - acc.voltage_empty) * acc.initial_soc}


@ti.func
def envelope(ep: ti.template(), w):
    """Full torque of one motor at speed w [rad/s]: T_peak, P / |w| above the base speed, 0 at w_max."""
    aw = ti.abs(w)
    t = ep.peak_torque
    if aw > ep.base_speed:
        t = ep.motor_power / aw
    if aw >= ep.max_speed:
        t = 0.0
    return t


@ti.func
def open_voltage(ep: ti.template(), soc):
    return ep.voltage_empty + (ep.voltage_full - ep.voltage_empty) * soc


@ti.func
def discharge_limit(ep: ti.template(), soc):
    """Largest terminal power [W]: the power cap, and the voltage floor V_oc - I R >= V_min, i.e.
    P <= V_min (V_oc - V_min) / R (never beyond the pack's V_oc^2 / 4R); none once empty."""
    voc = open_voltage(ep, soc)
    lim = ep.power_cap
    if ep.resistance > 0.0:
        lim = ti.min(lim, ti.max(ep.min_voltage * (voc - ep.min_voltage) / ep.resistance, 0.0))
    elif voc <= ep.min_voltage:
        lim = 0.0
    if soc <= 0.0:
        lim = 0.0
    return lim


@ti.func
def motor_speeds(ep: ti.template(), pp: ti.template(), omega):
    """Each driven wheel's motor speed (vec4, 0 at an undriven wheel): G omega_i per wheel, or G x the
    mean driven-wheel speed for the one motor behind the differential."""
    w = ep.reduction * omega * pp.driven
    if ep.per_wheel == 0:
        w = pp.driven * (ep.reduction * omega.dot(pp.driven) / pp.n_driven)
    return w


@ti.func
def full_torques(ep: ti.template(), pp: ti.template(), w):
    """Each motor's full torque (vec4 by wheel; with one motor, its torque shared by the driven wheels)."""
    t = ti.Vector([envelope(ep, w[0]), envelope(ep, w[1]), envelope(ep, w[2]), envelope(ep, w[3])]) * pp.driven
    if ep.per_wheel == 0:
        t = t / pp.n_driven
    return t


@ti.func
def motors(p: ti.template(), s: ti.template(), omega):
    """The motors at the start of the step: their speeds and full torques (vec4s by wheel, as
    ``motor_speeds`` and ``full_torques``) and the accumulator's discharge limit [W]. Worked out once a
    step, for the pedals' feed-forward (``available``) and the drive (``drive``)."""
    ep = p.electric
    w = motor_speeds(ep, p.powertrain, omega)
    return w, full_torques(ep, p.powertrain, w), discharge_limit(ep, s.electric.soc)


@ti.func
def available(ep: ti.template(), w, full, lim):
    """Total motor torque full throttle gives now [N m], the power limit included (for the driver's pedal
    feed-forward, in the engine's place); w, full, lim from ``motors``."""
    shaft = (full * w).sum()
    shaft_lim = lim * ep.motor_efficiency
    total = full.sum()
    if shaft > shaft_lim:
        total *= shaft_lim / shaft
    return total


@ti.func
def yaw_moment(p: ti.template(), vx, yaw_rate, steer):
    """Torque vectoring's yaw moment [N m]: gain x (reference - actual yaw rate), reference from the
    linear single-track model r = v delta / (L + K v^2), capped at mu g / v; none below 1 m/s (vx,
    yaw_rate: the car's at the start of the step)."""
    ep = p.electric
    mz = 0.0
    if vx > 1.0:
        r_ref = vx * steer / (p.chassis.wheelbase + ep.tv_understeer * vx * vx)
        cap = ep.tv_mu * G / vx
        r_ref = clamp(r_ref, -cap, cap)
        mz = clamp(ep.tv_gain * (r_ref - yaw_rate), -ep.tv_max_moment, ep.tv_max_moment)
    return mz


@ti.func
def drive(p: ti.template(), s: ti.template(), throttle, t_brake, omega, steer, w, full, lim, vx, yaw_rate, dt):
    """Drive torque at each wheel and the friction brakes' torque (vec4s) for this step; updates the
    accumulator (state of charge, energy counters, terminal power and voltage). w, full, lim: the motors'
    speeds, full torques and the discharge limit at the start of the step (``motors``); vx, yaw_rate:
    the car's at the start of the step."""
    ep = p.electric
    pp = p.powertrain
    driven = pp.driven
    G_ = ep.reduction
    eta_g = ep.gear_efficiency
    eta_m = ep.motor_efficiency
    t_m = throttle * full  # motor torque, by the wheel it drives
    if ep.tv_on != 0:
        # a yaw moment M on an axle of track t: wheel forces -M/t (left) and +M/t (right), split between
        # the driven axles; as motor torque, (M / t) R / (G eta)
        mz = yaw_moment(p, vx, yaw_rate, steer)
        n_axles = ti.select(driven[0] > 0.5, 1.0, 0.0) + ti.select(driven[2] > 0.5, 1.0, 0.0)
        t_f = p.chassis.corner_y[0] - p.chassis.corner_y[1]
        t_r = p.chassis.corner_y[2] - p.chassis.corner_y[3]
        k = mz / n_axles * p.tyre.radius / (G_ * eta_g)
        side = ti.Vector([-1.0 / t_f, 1.0 / t_f, -1.0 / t_r, 1.0 / t_r])
        lo = -ep.regen_torque * driven
        t_m = ti.min(ti.max(t_m + k * side * driven, ti.max(lo, -full)), full)
    # regeneration: each driven wheel's share of the brake demand, at the motor, regen first
    speed_w = ti.abs(omega) * p.tyre.radius
    fade = ti.min(speed_w / ti.max(ep.regen_min_speed, 1e-6), 1.0)
    if ep.regen_min_speed <= 0.0:
        fade = ti.select(speed_w > 0.0, 1.0, 0.0)
    demand_m = t_brake * driven * eta_g / G_  # motor torque that would stand in for the friction brake
    if ep.per_wheel == 0:
        demand_m = driven * (demand_m.sum() / pp.n_driven)  # one motor: its torque splits equally
    share = ti.select(ep.per_wheel != 0, 1.0, pp.n_driven)  # wheels one motor's torque is shared by
    regen = ti.min(demand_m, ti.min(ep.regen_torque * fade / share, full))
    sgn = ti.select(omega >= 0.0, 1.0, -1.0)
    t_m = t_m - sgn * regen * driven
    # electrical power: motoring T w / eta_m, generating T w eta_m (w: the motor's speed)
    p_mech = t_m * w
    p_pos = (ti.max(p_mech, 0.0)).sum() / eta_m
    p_neg = (ti.min(p_mech, 0.0)).sum() * eta_m
    soc = s.electric.soc
    charge_lim = ti.select(soc < 1.0, ep.regen_power, 0.0)
    if -p_neg > charge_lim:  # the accumulator takes no more than this
        scale = charge_lim / -p_neg
        t_m = ti.select(p_mech < 0.0, t_m * scale, t_m)
        p_neg *= scale
    if p_pos + p_neg > lim:  # the power cap and the voltage floor: all motoring torque scaled together
        scale = ti.max(lim - p_neg, 0.0) / p_pos
        t_m = ti.select(p_mech > 0.0, t_m * scale, t_m)
        p_pos *= scale
    power = p_pos + p_neg
    # torque at the wheel: motoring through the reduction's efficiency, regenerating back through it
    t_w = ti.select(t_m * sgn >= 0.0, t_m * G_ * eta_g, t_m * G_ / eta_g)
    friction = ti.max(t_brake - ti.max(-t_w * sgn, 0.0), 0.0)
    # accumulator
    voc = open_voltage(ep, soc)
    current = power / voc
    if ep.resistance > 0.0:
        current = 2.0 * power / (voc + ti.sqrt(ti.max(voc * voc - 4.0 * ep.resistance * power, 0.0)))
    s.electric.soc, s.electric.soc_carry = kahan(soc, s.electric.soc_carry, -voc * current * dt / ep.capacity)
    s.electric.energy_out, s.electric.energy_out_carry = kahan(s.electric.energy_out, s.electric.energy_out_carry,
                                                               ti.max(power, 0.0) * dt)
    s.electric.energy_in, s.electric.energy_in_carry = kahan(s.electric.energy_in, s.electric.energy_in_carry,
                                                             ti.max(-power, 0.0) * dt)
    s.electric.power = power
    s.electric.voltage = voc - current * ep.resistance
    s.electric.wheel_torque = t_w
    return t_w, friction


@ti.func
def plan_force(p: ti.template(), v):
    """The motors' full drive force at speed v [N] for the speed plan: every motor's envelope at
    G v / R through the reduction, within the discharge limit at the start's state of charge."""
    ep = p.electric
    R = p.tyre.radius
    w = ep.reduction * v / R
    force = ep.n_motors * envelope(ep, w) * ep.reduction * ep.gear_efficiency / R
    shaft = discharge_limit(ep, ep.initial_soc) * ep.motor_efficiency
    if v > V_LOW * 0.1:
        force = ti.min(force, shaft * ep.gear_efficiency / v)
    return force
