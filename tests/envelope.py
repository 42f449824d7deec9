"""A vehicle spec as the 4-wheel quasi-steady envelope of ``ti_vehsim.track.speedplan``: the
independent QSS the kernel's own speed plan is tested against (numpy, written apart from it)."""

from __future__ import annotations

import numpy as np

from ti_vehsim.config.schema import VehicleSpec
from ti_vehsim.model.aero import axle_downforce, drag_factor
from ti_vehsim.model.chassis import corners
from ti_vehsim.model.maths import G
from ti_vehsim.model.ride import roll_gradient, roll_share_front
from ti_vehsim.model.tyre import grip_line
from ti_vehsim.track.speedplan import EnvelopeVehicle


def envelope_vehicle(v: VehicleSpec) -> EnvelopeVehicle:
    """Peak tyre forces from the same load-dependent friction line the kernel's plan uses, engine
    force at the best gear for each speed (with the rotating parts it spins up), brakes from their
    torque and bias, aero and rolling resistance from the spec."""
    mu0x, mu1x, mu0y, mu1y = grip_line(v)
    pt = v.powertrain
    R = v.tyre.loaded_radius
    ratios = np.array(pt.gear_ratios) * pt.final_drive
    rpm_tab, tq_tab = np.array(pt.torque_curve.rpm), np.array(pt.torque_curve.torque)
    kf, kr = axle_downforce(v.aero)
    c = corners(v)
    m, k_drag, c_rr = c.m_total, drag_factor(v.aero), v.tyre.rolling_resistance
    wheels_mass = 4 * v.tyre.wheel_inertia / R ** 2
    n_driven = {"rear": 2, "front": 2, "all": 4}[pt.driven_axle]

    def peak_force(fz):
        fz = np.asarray(fz, dtype=float)
        return np.maximum(mu0x + mu1x * fz, 0.05) * fz, np.maximum(mu0y + mu1y * fz, 0.05) * fz

    def drive_force(speed):
        speed = np.asarray(speed, dtype=float)
        rpm_w = speed[..., None] / R * ratios * 60 / (2 * np.pi)
        rpm = np.maximum(rpm_w, pt.clutch_rpm)
        # as equivalent mass: the wheels, and the engine and gearbox once the clutch is engaged
        spin = wheels_mass + np.where(rpm_w >= pt.clutch_rpm, pt.engine_inertia * ratios ** 2 / R ** 2, 0.0)
        f = np.interp(rpm, rpm_tab, tq_tab) * ratios * pt.efficiency / R
        f[rpm >= pt.rev_limit_rpm] = 0.0
        # the engine also spins up the engine, gearbox and wheels: the force that would give the same
        # acceleration to the car's mass alone, in the gear that accelerates best
        res = (k_drag * speed * speed + c_rr * (m * G + (kf + kr) * speed * speed))[..., None]
        return (res + m * (f - res) / (m + spin)).max(axis=-1)

    def camber(speed, ay):
        """Inclination of the outer-front, inner-front, outer-rear, inner-rear wheels into the turn:
        the static camber (negative = top in, which leans the outer wheel into the turn), the bump
        camber of the axle's compression under its downforce, and the roll's lean of every wheel
        out of the turn (the body rolls out by roll_gradient x ay)."""
        roll = roll_gradient(v) * ay
        out = []
        for axle, k_df in ((v.suspension.front, kf), (v.suspension.rear, kr)):
            top_out = np.radians(axle.static_camber_deg) + axle.camber_bump * k_df * speed ** 2 / (2 * axle.spring_rate)
            out += [-top_out - axle.camber_roll * roll, top_out - axle.camber_roll * roll]
        return tuple(out)

    cambered = v.tyre.camber_stiffness > 0 or v.tyre.camber_grip_loss > 0
    return EnvelopeVehicle(
        mass=c.m_total, cg_to_front_axle=v.cg.x, wheelbase=v.geometry.wheelbase, cg_height=v.cg.z,
        track_front=v.geometry.track_front, track_rear=v.geometry.track_rear, peak_force=peak_force,
        drive_force=drive_force, driven_axle=pt.driven_axle, brake_force_max=v.brakes.max_torque / R, g=G,
        k_df_front=kf, k_df_rear=kr, k_drag=drag_factor(v.aero), rolling_resistance=v.tyre.rolling_resistance,
        brake_bias_front=v.brakes.bias_front, traction_mass=(4 - n_driven) * v.tyre.wheel_inertia / R ** 2,
        roll_share_front=roll_share_front(v), steered_front=True, camber=camber if cambered else None,
        camber_stiffness=v.tyre.camber_stiffness, camber_grip_loss=v.tyre.camber_grip_loss,
    )
