"""The benchmark scene's step written in NumPy, vectorised over vehicles: what a Python user writes
instead of a Taichi kernel, and the baseline of ``speedup_vs_numpy`` in ``ti-vehsim bench``.

It covers what the benchmark scene (``scenes/fs_steady_circle.yaml``) uses, with the kernel's
equations, parameters (``engine.params.lane_params``) and time step: Magic Formula tyres with
combined slip, the engine table, gearbox and open differential, brakes, aero, the implicit-midpoint
ride, the linearly implicit wheel spin, the second-order planar chassis, the path-following driver
holding a speed with traction control and anti-lock on the end-of-step slip, the checks and the
metrics. Trigonometry is NumPy's (the kernel's polynomials exist for the kernel's sake). It is held
to the kernel within a stated tolerance on that scene (``tests/test_bench.py``), not bit for bit,
and refuses other scenes.

A per-vehicle scalar is an ``(N, 1)`` column and a per-wheel quantity an ``(N, 4)`` array.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ti_vehsim.engine import params as P
from ti_vehsim.model.codes import SlipLimiter, Status, SteerMode, TyreModel
from ti_vehsim.model.driver import LIMITER_BISECTIONS
from ti_vehsim.model.maths import RPM, V_LOW, G
from ti_vehsim.model.path import path_arrays

SCENE_NOTE = "a Magic Formula car holding a speed on a closed path (steer: path, speed:), flat road"


def _columns(rows: list[dict], real) -> SimpleNamespace:
    """Per-vehicle nested dicts -> one namespace per group of (N, 1) / (N, k) arrays."""
    out = {}
    for group in rows[0]:
        cols = {}
        for name in rows[0][group]:
            a = np.array([r[group][name] for r in rows])
            a = a.reshape(len(rows), -1)
            cols[name] = a.astype(np.int32 if np.issubdtype(a.dtype, np.integer) else real)
        out[group] = SimpleNamespace(**cols)
    return SimpleNamespace(**out)


def _sum4(a):
    return a[:, 0:1] + a[:, 1:2] + a[:, 2:3] + a[:, 3:4]


def _clamp(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def _kahan(total, carry, x):
    """Compensated sum, as the kernel keeps positions, heading, distance and fuel."""
    y = x - carry
    t = total + y
    return t, (t - total) - y


class NumpyBench:
    """N vehicles of one benchmark-like scene, stepped together."""

    def __init__(self, loaded: list, fp: str = "f64") -> None:
        self.real = np.float32 if fp == "f32" else np.float64
        first = loaded[0]
        sc = first.scene
        sec = sc.manoeuvre.sectors
        if (sc.track is not None or sc.manoeuvre.circle is None or len(sec) != 1 or sec[0].steer != "path"
                or sec[0].speed is None or sc.road.profile != "flat" or sc.manoeuvre.hold_still
                or any(ls.vehicle.tyre.model != "magic_formula" for ls in loaded)):
            raise ValueError(f"the NumPy baseline covers {SCENE_NOTE}; {sc.name} is not one")
        made: dict[int, tuple] = {}  # one conversion per distinct loaded scene (the bench repeats one)
        for ls in loaded:
            if id(ls) not in made:
                made[id(ls)] = (P.lane_params(ls.vehicle, ls.scene), P.initial_state(ls.vehicle, ls.scene))
        rows = [made[id(ls)][0] for ls in loaded]
        init = [made[id(ls)][1] for ls in loaded]
        self.n = len(loaded)
        self.p = _columns(rows, self.real)
        self.s = _columns(init, self.real)
        r = self.real
        self.sector = SimpleNamespace(speed=r(sec[0].speed), ramp=r(sec[0].speed_ramp), end=r(sec[0].exit.value))
        path = path_arrays(sc)
        self.path = SimpleNamespace(x=path.x.astype(r), y=path.y.astype(r), n=len(path.x), ds=r(path.ds),
                                    w=path.w.astype(r))
        s = self.s
        s.tyre.load = self.p.ride.static_tyre_load.copy()
        s.driver.drift = self._drift(s.chassis.vx, s.chassis.vy)
        self.m = SimpleNamespace(top_speed=np.zeros((self.n, 1), r), max_lateral_accel=np.zeros((self.n, 1), r),
                                 min_wheel_load=np.full((self.n, 1), 1e30, r), max_roll=np.zeros((self.n, 1), r))

    @staticmethod
    def _drift(vx, vy):
        return np.where(np.sqrt(vx * vx + vy * vy) > 1.0, -np.arctan2(vy, vx), 0.0)

    def _table_torque(self, rpm):
        pp = self.p.powertrain
        n = pp.n_torque_points
        rows = np.arange(self.n)[:, None]
        used = np.arange(pp.torque_rpm.shape[1])[None, :] < n
        k = np.sum((pp.torque_rpm <= rpm) & used, axis=1, keepdims=True)
        k = np.minimum(np.maximum(k, 1), n - 1)
        r0, r1 = pp.torque_rpm[rows, k - 1], pp.torque_rpm[rows, k]
        v0, v1 = pp.torque[rows, k - 1], pp.torque[rows, k]
        tq = np.where(rpm > pp.torque_rpm[:, 0:1], v0 + (v1 - v0) * (rpm - r0) / (r1 - r0), pp.torque[:, 0:1])
        return np.where(rpm >= pp.torque_rpm[rows, n - 1], pp.torque[rows, n - 1], tq)

    def _ratio(self, gear):
        ratios = self.p.powertrain.ratios
        return ratios[np.arange(self.n)[:, None], np.clip(gear - 1, 0, ratios.shape[1] - 1)]

    def _forces(self, sx, sy, fz):
        tp = self.p.tyre
        se = np.maximum(np.sqrt(sx * sx + sy * sy), 1e-4)
        alpha = np.arctan(se)
        scale = np.maximum(1.0 + tp.load_sensitivity * (fz - tp.nominal_load) / tp.nominal_load, 0.1) * fz * tp.grip_scale

        def magic(x, b, c, d, e):
            bx = b * x
            psi = bx - e * (bx - np.arctan(bx))
            phi = c * np.arctan(psi)
            return d * np.sin(phi), d * np.cos(phi) * c * (b - e * (b - b / (1.0 + bx * bx))) / (1.0 + psi * psi)

        fx0, _ = magic(se, tp.b_x, tp.c_x, tp.mu_x * scale, tp.e_x)
        fy0, dfy_da = magic(alpha, tp.b_y, tp.c_y, tp.mu_y * scale, tp.e_y)
        c2 = (sy / se) ** 2
        kx, ky = fx0 / se, fy0 / se
        return kx * sx, ky * sy, kx, ky, dfy_da / (1.0 + se * se) * c2 + ky * (1.0 - c2)

    def _resistance(self, v):
        p = self.p
        load = (p.chassis.dry_mass + p.powertrain.start_fuel) * G + (p.aero.downforce_front + p.aero.downforce_rear) * v * v
        return p.aero.drag_factor * v * v + (p.tyre.rolling_resistance + p.tyre.rolling_resistance_speed * v * v) * load

    def _pedals(self, speed, v_target, a_target, fy_w, cs_w, sn_w):
        """Throttle and brake holding a speed target: feed-forward of its acceleration (unless that takes
        the car further from it), the error over the response time, the force with the rotating parts,
        drag, rolling resistance and cornering scrub."""
        p, s = self.p, self.s
        pp, R = p.powertrain, p.tyre.radius
        error = v_target - speed
        a_cmd = error / p.driver.speed_response_time
        a_cmd = np.where(((a_target < 0.0) & (error > 0.0)) | ((a_target > 0.0) & (error < 0.0)), a_cmd, a_cmd + a_target)
        ratio = self._ratio(s.powertrain.gear)
        rpm_w = (_sum4(s.wheels.omega * pp.driven) / pp.n_driven) * RPM * ratio
        spin = 4.0 * p.wheels.inertia + np.where(rpm_w >= pp.clutch_rpm, pp.engine_inertia * ratio * ratio, 0.0)
        cs = s.chassis
        scrub = -(_sum4(-fy_w * sn_w) * cs.vx + _sum4(fy_w * cs_w) * cs.vy) / np.maximum(
            np.sqrt(cs.vx * cs.vx + cs.vy * cs.vy), 1.0)
        force = (p.chassis.dry_mass + s.powertrain.fuel + spin / (R * R)) * a_cmd + self._resistance(speed) + scrub
        rpm = np.maximum(rpm_w, pp.clutch_rpm)
        full = np.where(rpm >= pp.rev_limit, 0.0, self._table_torque(rpm)) * ratio * pp.efficiency / R
        brake_force = _sum4(p.brakes.max_torque) / R
        return _clamp(force / np.maximum(full, 1.0), 0.0, 1.0), _clamp(-force / brake_force, 0.0, 1.0)

    @staticmethod
    def _slip_limit(target, slip_deg, model, max_slip, aggression):
        active = (model != SlipLimiter.off) & (slip_deg > max_slip) & (target > 0.0)
        expo = target * np.power(max_slip / np.maximum(slip_deg, 1e-30), 0.02 * aggression)
        lin = target - 0.01 * aggression * (slip_deg - max_slip)
        out = np.where(active, np.where(model == SlipLimiter.exponential, expo, lin), target)
        return _clamp(out, 0.0, 1.0)

    def _limited(self, target, model, max_slip, aggression, longitudinal, watched, omega0, per_pedal, u_new, sy):
        """The pedal p in [0, target] with p = slip_limit(target, slip(p)), slip(p) the worst watched
        wheel's slip at the end of the step: the kernel's ITP solve, on the vehicles whose limiter acts."""
        R = self.p.tyre.radius

        def slip(pedal, rows):
            sl = (omega0[rows] + per_pedal[rows] * pedal) * R - u_new[rows]
            sl = np.where(u_new[rows] * (u_new[rows] + sl) < 0.0, -u_new[rows], sl)
            sx = sl / np.maximum(np.maximum(np.abs(u_new[rows] + sl), np.abs(u_new[rows])), V_LOW)
            worst = np.where(longitudinal[rows] != 0, np.max(np.abs(sx) * watched[rows], axis=1, keepdims=True),
                             np.max(np.sqrt(sx * sx + sy[rows] ** 2) * watched[rows], axis=1, keepdims=True))
            return np.degrees(np.arctan(worst))

        out = _clamp(target, 0.0, 1.0)
        every = slice(None)
        active = (model != SlipLimiter.off) & (out > 0.0)
        yb = out - self._slip_limit(out, slip(out, every), model, max_slip, aggression)
        rows = np.flatnonzero((active & (yb > 0.0))[:, 0])
        if rows.size:
            top, m, k, a = out[rows], model[rows], max_slip[rows], aggression[rows]
            h = lambda x, r: x - self._slip_limit(top[r], slip(x, rows[r]), m[r], k[r], a[r])  # noqa: E731
            lo, hi, y_hi = np.zeros_like(top), top.copy(), yb[rows]
            y_lo = h(lo, slice(None))
            result = np.where(y_lo >= 0.0, 0.0, 0.5 * (lo + hi))
            eps, k1, radius = top / 2 ** (LIMITER_BISECTIONS + 1), 0.2 / top, top.copy()
            going = y_lo < 0.0  # ITP (as the kernel) on the rows not yet within 2 eps
            for _ in range(LIMITER_BISECTIONS + 2):
                if not going.any():
                    break
                g = np.flatnonzero(going[:, 0])
                a_, b_, ya, yb_ = lo[g], hi[g], y_lo[g], y_hi[g]
                mid, r = 0.5 * (a_ + b_), radius[g] - 0.5 * (b_ - a_)
                x_f = (yb_ * a_ - ya * b_) / (yb_ - ya)
                sigma = np.where(mid >= x_f, 1.0, -1.0)
                delta = k1[g] * (b_ - a_) ** 2
                x_t = np.where(delta <= np.abs(mid - x_f), x_f + sigma * delta, mid)
                x = np.where(np.abs(x_t - mid) <= r, x_t, mid - sigma * r)
                radius[g] *= 0.5
                y = h(x, g)
                up, down = y > 0.0, y < 0.0
                lo[g] = np.where(down | ~up, x, a_)
                hi[g] = np.where(up | ~down, x, b_)
                y_lo[g] = np.where(down, y, ya)
                y_hi[g] = np.where(up, y, yb_)
                result[g] = 0.5 * (lo[g] + hi[g])
                going[g] = hi[g] - lo[g] > 2.0 * eps[g]
            out = out.copy()
            out[rows] = result
        return out

    def _ride(self, contact, zr, zr_dot, f_body, m_sprung, dt):
        cp, rp, rs = self.p.chassis, self.p.ride, self.s.ride
        qb, vb = [rs.z, rs.roll, rs.pitch], [rs.vz, rs.roll_rate, rs.pitch_rate]
        kg = -m_sprung * G * cp.cg_height
        qm = [qb[i] + 0.5 * dt * vb[i] for i in range(3)]
        J = [np.ones_like(cp.corner_y), cp.corner_y, -cp.corner_x]
        dot = lambda q: J[0] * q[0] + J[1] * q[1] + J[2] * q[2]  # noqa: E731
        zu_mid = rs.zu + 0.5 * dt * rs.vzu
        f_susp = rp.spring_rate * (zu_mid - dot(qm)) + rp.damping * (rs.vzu - dot(vb))
        on = contact > 0.5
        f_tyre = np.where(on, rp.tyre_rate * (zr - zu_mid) + rp.tyre_damping * (zr_dot - rs.vzu), -rp.static_tyre_load)
        wt = np.where(on, rp.tyre_damping * dt / 2.0 + rp.tyre_rate * dt * dt / 4.0, 0.0)
        ru = (-f_susp + f_tyre) * dt
        wv = rp.damping * dt / 2.0 + rp.spring_rate * dt * dt / 4.0
        a_uu = rp.unsprung_mass + wv + wt
        # the 3x3 body system after eliminating the wheels (Schur complement), all vehicles at once
        n = self.n
        S = np.zeros((n, 3, 3), self.real)
        S[:, 0, 0] = m_sprung[:, 0]
        S[:, 1, 1] = (cp.roll_inertia + kg * dt * dt / 4.0)[:, 0]
        S[:, 2, 2] = (cp.pitch_inertia + kg * dt * dt / 4.0)[:, 0]
        Jm = np.stack(J, axis=2)  # (n, 4, 3)
        coef = wv * (1.0 - wv / a_uu)
        S += np.einsum("nw,nwi,nwj->nij", coef, Jm, Jm)
        rb = np.stack([f_body[0], f_body[1] - kg * qm[1], f_body[2] - kg * qm[2]], axis=1)[:, :, 0]
        rb = (rb + np.einsum("nw,nwi->ni", f_susp, Jm)) * dt
        rhs = rb + np.einsum("nw,nwi->ni", wv * ru / a_uu, Jm)
        dvb = np.linalg.solve(S, rhs[:, :, None])[:, :, 0]
        dv = [dvb[:, i:i + 1] for i in range(3)]
        dvu = (ru + wv * dot(dv)) / a_uu
        rs.z, rs.roll, rs.pitch = [qb[i] + dt * (vb[i] + 0.5 * dv[i]) for i in range(3)]
        rs.vz, rs.roll_rate, rs.pitch_rate = [vb[i] + dv[i] for i in range(3)]
        rs.zu = rs.zu + dt * (rs.vzu + 0.5 * dvu)
        rs.vzu = rs.vzu + dvu

    def step(self) -> None:
        p, s = self.p, self.s
        cp, cs, tp, pp, dp = p.chassis, s.chassis, p.tyre, p.powertrain, p.driver
        dt = p.run.dt
        speed = np.sqrt(cs.vx * cs.vx + cs.vy * cs.vy)
        # road (flat) and tyre loads
        zr = np.zeros_like(s.ride.zu)
        zr_dot = (zr - s.road.height_prev) / dt
        rp = p.ride
        deflection = rp.static_tyre_load / rp.tyre_rate + zr - s.ride.zu
        f = rp.static_tyre_load + rp.tyre_rate * (zr - s.ride.zu) + rp.tyre_damping * (zr_dot - s.ride.vzu)
        on = (deflection > 0.0) & (f > 0.0)
        fz, contact = np.where(on, f, 0.0), on.astype(self.real)
        # tyres
        zero = np.zeros_like(cs.vx)

        def wheel_u(vx, vy, r, c, sn):  # contact-patch velocities in the wheel frames (cos c, sin sn)
            u_b, v_b = vx - r * cp.corner_y, vy + r * cp.corner_x
            return u_b * c + v_b * sn, -u_b * sn + v_b * c

        # driver's steer first (it needs no tyre quantity): pure pursuit of the path, counter-steer
        # damping; the tyres see the road-wheel angle of the middle of the step
        c_yaw, s_yaw = np.cos(cs.yaw), np.sin(cs.yaw)
        course_rate = (cs.vx * cs.ay - cs.vy * cs.ax) / np.maximum(speed * speed, 1.0)
        raw = np.where(speed <= 1.0, 0.0, cs.yaw_rate - course_rate)
        s.driver.drift_rate = s.driver.drift_rate + (raw - s.driver.drift_rate) * dt / (dp.reaction_time + dt)
        path = self.path
        look = np.maximum(dp.min_preview, dp.preview_time * speed)
        k = np.mod(s.path.index + (look / path.ds).astype(np.int32) + 1, path.n)
        dx, dy = path.x[k] - cs.x, path.y[k] - cs.y
        yb = -s_yaw * dx + c_yaw * dy
        steer_t = np.arctan(2.0 * cp.wheelbase * yb / np.maximum(dx * dx + dy * dy, 1e-6)) \
            - dp.counter_steer_gain * s.driver.drift_rate
        target = _clamp(steer_t, -dp.max_steer, dp.max_steer)
        step_max = dp.max_steer_rate * dt
        steer = s.driver.steer + _clamp(target - s.driver.steer, -step_max, step_max)
        steer_mid = _clamp(steer + 0.5 * (steer - s.driver.steer), -dp.max_steer, dp.max_steer)
        # tyres
        wheel_steer = np.concatenate([steer_mid, steer_mid, zero, zero], axis=1)
        cs_w, sn_w = np.cos(wheel_steer), np.sin(wheel_steer)
        u_w, v_w = wheel_u(cs.vx, cs.vy, cs.yaw_rate, cs_w, sn_w)
        wr = s.wheels.omega * tp.radius
        d = np.maximum(np.maximum(np.abs(wr), np.abs(u_w)), V_LOW)
        sx, sy = (wr - u_w) / d, -v_w / d
        fx_w, fy_w, kx, ky, ky_t = self._forces(sx, sy, fz)
        ap = p.aero
        drag = ap.drag_factor * cs.vx * np.abs(cs.vx)
        df_f, df_r = ap.downforce_front * cs.vx * cs.vx, ap.downforce_rear * cs.vx * cs.vx
        t_in = s.clock.t - s.driver.sector_start
        throttle_t, brake_t = self._pedals(speed, self.sector.speed + self.sector.ramp * t_in, self.sector.ramp,
                                           fy_w, cs_w, sn_w)
        # planar chassis (it needs no pedal)
        fx_b, fy_b = fx_w * cs_w - fy_w * sn_w, fx_w * sn_w + fy_w * cs_w
        mass = cp.dry_mass + s.powertrain.fuel
        fx_tot, fy_tot = _sum4(fx_b) - drag, _sum4(fy_b)
        mz = _sum4(cp.corner_x * fy_b - cp.corner_y * fx_b)
        cs.ax, cs.ay = fx_tot / mass, fy_tot / mass
        vx0, vy0, r0 = cs.vx, cs.vy, cs.yaw_rate
        cs.yaw_rate = cs.yaw_rate + dt * mz / cp.yaw_inertia
        h = 0.25 * dt * (r0 + cs.yaw_rate)
        bx, by = vx0 + dt * cs.ax + h * vy0, vy0 + dt * cs.ay - h * vx0
        cs.vx, cs.vy = (bx + h * by) / (1.0 + h * h), (by - h * bx) / (1.0 + h * h)
        c_mid = c_yaw - h * s_yaw - 0.5 * h * h * c_yaw
        s_mid = s_yaw + h * c_yaw - 0.5 * h * h * s_yaw
        ux, uy = 0.5 * (vx0 + cs.vx), 0.5 * (vy0 + cs.vy)
        cs.x, cs.x_carry = _kahan(cs.x, cs.x_carry, dt * (ux * c_mid - uy * s_mid))
        cs.y, cs.y_carry = _kahan(cs.y, cs.y_carry, dt * (ux * s_mid + uy * c_mid))
        cs.yaw, cs.yaw_carry = _kahan(cs.yaw, cs.yaw_carry, 2.0 * h)
        cs.distance, cs.distance_carry = _kahan(cs.distance, cs.distance_carry, 0.5 * dt * (
            np.sqrt(vx0 * vx0 + vy0 * vy0) + np.sqrt(cs.vx * cs.vx + cs.vy * cs.vy)))
        u_new, v_new = wheel_u(cs.vx, cs.vy, cs.yaw_rate, cs_w, sn_w)
        # powertrain and the wheels' response over the step: g = dt / (I (1 + eps)) per N m, the open
        # differential's carrier (engine and gearbox inertia) on the mean driven-wheel speed, implicitly
        R, omega = tp.radius, s.wheels.omega
        ratio = self._ratio(s.powertrain.gear)
        rpm_w = (_sum4(s.wheels.omega * pp.driven) / pp.n_driven) * RPM * ratio
        shifting = s.powertrain.shift_timer > 0.5 * dt
        rpm = np.maximum(rpm_w, pp.clutch_rpm)
        full_torque = np.where(rpm >= pp.rev_limit, 0.0, self._table_torque(rpm))
        carrier = np.where(rpm_w >= pp.clutch_rpm, pp.engine_inertia * ratio * ratio, 0.0)
        inertia = p.wheels.inertia + np.zeros_like(pp.driven)
        t_rest = p.wheels.bearing_friction + tp.radius * fz * (tp.rolling_resistance
                                                               + tp.rolling_resistance_speed * u_w * u_w)
        eps = dt * R * R * kx / (d * inertia)
        g = dt / (inertia * (1.0 + eps))
        n = pp.n_driven
        k = carrier / (n * dt)

        def carrier_share(delta):  # the driven wheels' change once the carrier's inertia acts on their mean
            return delta - pp.driven * (g * (k * _sum4(delta * pp.driven) / n / (1.0 + k * _sum4(g * pp.driven) / n)))

        # traction control and anti-lock on the slip the step ends on: the wheels' speeds with no pedal
        # and what full throttle and full brake add
        w_old = _sum4(omega * pp.driven) / n
        du = (u_new - u_w) / R
        free0 = omega + du + g * (-R * fx_w - np.where(omega > 0.0, 1.0, -1.0) * t_rest - inertia * du / dt)
        omega0 = np.where(carrier > 0.0, w_old + carrier_share(free0 - w_old), free0)
        per_th = g * np.where(shifting, 0.0, pp.driven * (full_torque * ratio * pp.efficiency / n))
        per_th = np.where(carrier > 0.0, carrier_share(per_th), per_th)
        per_br = -np.where(omega >= 0.0, 1.0, -1.0) * g * p.brakes.max_torque
        per_br = np.where(carrier > 0.0, carrier_share(per_br), per_br)
        throttle = self._limited(throttle_t, dp.tc_model, dp.tc_max_slip, dp.tc_aggression, dp.tc_longitudinal,
                                 pp.driven, omega0 + per_br * _clamp(brake_t, 0.0, 1.0), per_th, u_new, sy)
        brake = self._limited(brake_t, dp.abs_model, dp.abs_max_slip, dp.abs_aggression, dp.abs_longitudinal,
                              np.ones_like(pp.driven), omega0 + per_th * throttle, per_br, u_new, sy)
        t_eng = np.where((rpm >= pp.rev_limit) | shifting, 0.0, self._table_torque(rpm) * throttle)
        t_drive = pp.driven * (t_eng * ratio * pp.efficiency / pp.n_driven)
        t_friction = brake * p.brakes.max_torque + t_rest
        # wheel spin, relative to the ground's motion over the step
        f_free = R * (t_drive - R * fx_w) / inertia
        dsl = dt * R * t_friction / inertia
        sl, du = omega * R - u_w, u_new - u_w
        sgn = np.where(omega > 0.0, 1.0, -1.0)
        rolling = (u_new + sl + (dt * f_free - sgn * dsl - du) / (1.0 + eps)) / R
        rolling = np.where(rolling * sgn <= 0.0, 0.0, rolling)
        sgn0 = np.where(f_free > 0.0, 1.0, -1.0)
        away = (u_new + sl + (dt * f_free - sgn0 * dsl - du) / (1.0 + eps)) / R
        stopped = np.where(dt * np.abs(f_free) > dsl, np.where(away * sgn0 <= 0.0, 0.0, away), 0.0)
        free = np.where(omega != 0.0, rolling, stopped)
        moved = w_old + carrier_share(free - w_old)
        omega = np.where(carrier > 0.0, np.where(moved * omega < 0.0, 0.0, moved), free)
        # the tyres' forces at the end of the step back to the chassis (trapezoid), linearly implicit
        d_new = np.maximum(np.maximum(np.abs(omega * R), np.abs(u_new)), V_LOW)
        dfx, dfy = kx * ((omega * R - u_new) / d_new - sx), ky_t * (-v_new / d_new - sy)
        kxu, kyv = kx / d_new, ky / d_new
        dfx_b, dfy_b = dfx * cs_w - dfy * sn_w, dfx * sn_w + dfy * cs_w
        h, hz = 0.5 * dt / mass, 0.5 * dt / cp.yaw_inertia
        dmz = _sum4(cp.corner_x * dfy_b - cp.corner_y * dfx_b)
        cs.vx = cs.vx + h * _sum4(dfx_b) / (1.0 + h * _sum4(kxu * cs_w * cs_w + kyv * sn_w * sn_w))
        cs.vy = cs.vy + h * _sum4(dfy_b) / (1.0 + h * _sum4(kxu * sn_w * sn_w + kyv * cs_w * cs_w))
        cs.yaw_rate = cs.yaw_rate + hz * dmz / (1.0 + hz * _sum4(kyv * cp.corner_x ** 2 + kxu * cp.corner_y ** 2))
        # ride
        m_sprung = cp.sprung_mass + s.powertrain.fuel
        share = m_sprung / mass
        a, b = cp.corner_x[:, 0:1], -cp.corner_x[:, 2:3]
        f_body = [-(df_f + df_r) + (pp.start_fuel - s.powertrain.fuel) * G, cp.cg_height * share * fy_tot,
                  -cp.cg_height * (share * fx_tot + drag) + a * df_f - b * df_r]
        self._ride(contact, zr, (zr - zr) / dt, f_body, m_sprung, dt)  # flat: the road at the step's end is zr
        # bookkeeping, shifts, fuel, path tracking
        s.road.height_prev = zr
        s.driver.steer, s.driver.throttle, s.driver.brake = steer, throttle, brake
        ps = s.powertrain
        ps.shift_timer = np.maximum(ps.shift_timer - dt, 0.0)
        up = (rpm_w > pp.upshift_rpm) & (ps.gear < pp.n_gears)
        down = (ps.gear > 1) & (rpm_w * self._ratio(ps.gear - 1) / ratio < pp.downshift_rpm)
        gear = np.where(up, ps.gear + 1, np.where(down, ps.gear - 1, ps.gear))
        shift = ~shifting & (gear != ps.gear)
        # a downshift is rev-matched by a blip: engine work, which burns fuel
        w_old = np.maximum(rpm_w, pp.clutch_rpm) / RPM
        w_new = np.maximum(rpm_w * self._ratio(gear) / ratio, pp.clutch_rpm) / RPM
        blip = np.where(shift & (gear < ps.gear), 0.5 * pp.engine_inertia * (w_new * w_new - w_old * w_old), 0.0)
        s.wheels.angle = s.wheels.angle + dt * omega
        s.wheels.omega = omega
        ps.gear = np.where(shift, gear, ps.gear)
        ps.shift_timer = np.where(shift, pp.shift_time, ps.shift_timer)
        work = np.maximum(t_eng, 0.0) * rpm / RPM * dt + blip
        ps.fuel, ps.fuel_carry = _kahan(ps.fuel, ps.fuel_carry, -pp.fuel_rate * work)
        ps.fuel_carry = np.where(ps.fuel < 0.0, 0.0, ps.fuel_carry)
        ps.fuel = np.maximum(ps.fuel, 0.0)
        ps.rpm = rpm
        s.clock.step = s.clock.step + 1
        s.clock.t = s.clock.step * dt
        s.tyre.load, s.tyre.fx, s.tyre.fy, s.tyre.slip_ratio = fz, fx_w, fy_w, sx
        s.tyre.slip_tan = -v_w / np.maximum(np.abs(u_w), V_LOW)
        s.driver.drift = self._drift(cs.vx, cs.vy)
        cand = np.mod(s.path.index + np.arange(-2, 9)[None, :], path.n)
        d2 = (path.x[cand] - cs.x) ** 2 + (path.y[cand] - cs.y) ** 2
        s.path.index = cand[np.arange(self.n), np.argmin(d2, axis=1)][:, None]
        j0, j1 = s.path.index, np.mod(s.path.index + 1, path.n)
        tx, ty = path.x[j1] - path.x[j0], path.y[j1] - path.y[j0]
        norm = np.maximum(np.sqrt(tx * tx + ty * ty), 1e-9)
        s.path.lateral_error = (tx * (cs.y - path.y[j0]) - ty * (cs.x - path.x[j0])) / norm
        # checks and metrics
        lp = p.limits
        finite = np.all(np.isfinite(np.concatenate([cs.vx, cs.vy, cs.yaw_rate, s.ride.z, omega], axis=1)), axis=1,
                        keepdims=True)
        speed = np.sqrt(cs.vx * cs.vx + cs.vy * cs.vy)
        bad = ~finite | (speed > lp.max_speed) | (np.abs(s.driver.drift) > lp.spin_drift)
        bad |= np.abs(s.path.lateral_error) > 0.5 * path.w[s.path.index] + lp.off_track_margin
        st = s.checks.status
        s.checks.status = np.where((st == Status.RUNNING) & bad, int(Status.DIVERGED), st)
        m = self.m
        m.top_speed = np.maximum(m.top_speed, speed)
        m.max_lateral_accel = np.maximum(m.max_lateral_accel, np.abs(cs.ay))
        m.min_wheel_load = np.minimum(m.min_wheel_load, np.min(fz, axis=1, keepdims=True))
        m.max_roll = np.maximum(m.max_roll, np.abs(s.ride.roll))

    def run(self, steps: int) -> int:
        with np.errstate(all="ignore"):
            for _ in range(steps):
                self.step()
        return steps


__all__ = ["NumpyBench", "SCENE_NOTE"]
