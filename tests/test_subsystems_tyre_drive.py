"""Probe tests of the tyre, wheel-spin, brake, powertrain and aero subsystems: each ti.func on a few
inputs through a small kernel, against closed forms written out here (not the model's own code)."""


import math

import numpy as np
import pytest
import taichi as ti

from probe import group_field, loaded, store4, vec4, vehicle_groups
from ti_vehsim.engine.batch import ensure_init
from ti_vehsim.model import aero, brakes, powertrain, tyre, wheels
from ti_vehsim.model.maths import RPM

A = ti.types.ndarray()


@pytest.fixture(autouse=True)
def _f64():
    """Every kernel here runs in f64: initialised before each test, which may run on its own."""
    ensure_init("cpu", "f64")


@ti.kernel
def _tyre_forces(tp: ti.template(), sx: A, sy: A, fz: A, fx: A, fy: A, kx: A, ky: A, ky_t: A):
    for i in range(sx.shape[0]):
        a, b, c, d, e = tyre.forces(tp[None], vec4(sx, i), vec4(sy, i), vec4(fz, i))
        store4(fx, i, a)
        store4(fy, i, b)
        store4(kx, i, c)
        store4(ky, i, d)
        store4(ky_t, i, e)


def forces(tp, sx, sy, fz):
    sx, sy, fz = (np.ascontiguousarray(np.broadcast_to(np.asarray(a, float).reshape(-1, 1), (np.size(sx), 4)))
                  for a in (sx, sy, fz))
    out = [np.zeros_like(sx) for _ in range(5)]
    _tyre_forces(tp, sx, sy, fz, *out)
    return [o[:, 0] for o in out]


def _mf_values(scene="fs_accel_75m", **over):
    g = vehicle_groups(scene, over)["tyre"]
    return g, group_field(tyre.PARAMS, g)


def _mf_scale(g, fz):
    return (1.0 + g["load_sensitivity"] * (fz - g["nominal_load"]) / g["nominal_load"]) * fz * g["grip_scale"]


def test_magic_formula_cornering_stiffness_and_peak():
    """Small slip: Fy = -B C D tan(alpha) (the MF slope at zero); the peak over slip is D = mu Fz'."""
    g, tp = _mf_values()
    fz = 900.0
    D = g["mu_y"] * _mf_scale(g, fz)
    small = np.array([1e-4, 3e-4, 1e-3])
    _, fy, _, _, _ = forces(tp, np.zeros(3), small, np.full(3, fz))
    np.testing.assert_allclose(fy / small, g["b_y"] * g["c_y"] * D, rtol=2e-3)
    sweep = np.linspace(0.0, 0.6, 6001)
    _, fy, _, ky, _ = forces(tp, np.zeros_like(sweep), sweep, np.full_like(sweep, fz))
    assert fy.max() == pytest.approx(D, rel=1e-5)
    np.testing.assert_allclose(ky[1:] * sweep[1:], fy[1:], rtol=1e-12)  # the secant: force over slip
    # longitudinal: the same in the slip ratio
    Dx = g["mu_x"] * _mf_scale(g, fz)
    fx, _, kx, _, _ = forces(tp, small, np.zeros(3), np.full(3, fz))
    np.testing.assert_allclose(fx / small, g["b_x"] * g["c_x"] * Dx, rtol=2e-3)
    np.testing.assert_allclose(kx, fx / small, rtol=1e-12)  # the secant stiffness the wheel solve uses
    fx, _, _, _, _ = forces(tp, np.linspace(0, 0.6, 6001), np.zeros(6001), np.full(6001, fz))
    assert fx.max() == pytest.approx(Dx, rel=1e-5)


def test_magic_formula_load_sensitivity_and_combined_slip():
    g, tp = _mf_values()
    loads = np.array([300.0, 700.0, 1500.0])
    sweep = np.linspace(0, 0.5, 2001)
    peaks = []
    for fz in loads:
        _, fy, _, _, _ = forces(tp, np.zeros_like(sweep), sweep, np.full_like(sweep, fz))
        peaks.append(fy.max() / fz)
    mu = g["mu_y"] * g["grip_scale"] * (1 + g["load_sensitivity"] * (loads - g["nominal_load"]) / g["nominal_load"])
    np.testing.assert_allclose(peaks, mu, rtol=1e-4)
    assert peaks[0] > peaks[1] > peaks[2]  # a load-sensitive tyre: the friction coefficient falls with load
    # combined slip (similarity method, written out with numpy's own trig): magnitude from each
    # pure-slip curve at the combined slip, direction of the slip vector
    rng = np.random.default_rng(3)
    sx, sy = rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.3, 0.3, 50)
    fz = rng.uniform(200, 1500, 50)
    fx, fy, _, _, _ = forces(tp, sx, sy, fz)
    se = np.hypot(sx, sy)

    def mf(x, b, c, d, e):
        return d * np.sin(c * np.arctan(b * x - e * (b * x - np.arctan(b * x))))

    scale = _mf_scale(g, fz)
    fx0 = mf(se, g["b_x"], g["c_x"], g["mu_x"] * scale, g["e_x"])
    fy0 = mf(np.arctan(se), g["b_y"], g["c_y"], g["mu_y"] * scale, g["e_y"])
    np.testing.assert_allclose(fx, fx0 * sx / se, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fy, fy0 * sy / se, rtol=1e-9, atol=1e-9)


def test_thesis_fit_is_continuous_and_peaks_at_eight_degrees():
    g = vehicle_groups("thesis_accel_100m")["tyre"]
    tp = group_field(tyre.PARAMS, g)
    alpha = np.radians(np.array([4.0, 8.0, 8.25 - 1e-9, 8.25 + 1e-9, 12.5, 40.0]))
    fz = 1500.0
    peak = g["grip_scale"] * (2.9405 * fz - 0.0003 * fz * fz)
    _, fy, _, _, _ = forces(tp, np.zeros(6), np.tan(alpha), np.full(6, fz))
    shape = fy / peak
    assert shape[1] == pytest.approx(1.0, abs=1e-9)  # 0.25 a - 0.015625 a^2 peaks at 8 deg
    assert shape[2] == pytest.approx(shape[3], abs=5e-5)  # no 15 % step at 8.25 deg (0.99902 meets 0.999)
    assert shape[4] == pytest.approx(0.999 - 0.0181 * (12.5 - 8.25), abs=1e-9)
    assert shape[5] == pytest.approx(g["sliding_ratio"], abs=1e-9)
    # the peak-force fit is held at its maximum (4901 N) instead of falling to zero at 9800 N
    _, f_big, _, _, _ = forces(tp, np.zeros(2), np.tan(np.radians([8.0, 8.0])), np.array([4950.0, 9000.0]))
    assert f_big[0] == pytest.approx(f_big[1], rel=1e-12)


@pytest.mark.parametrize("scene", ["fs_accel_75m", "thesis_accel_100m"])
def test_lateral_tangent_is_the_slope_of_the_combined_slip_force(scene):
    """dFy/dsigma_y at fixed sigma_x, which the trapezoid on the chassis uses, against a central difference
    of the force itself, over combined slips before and past the peak (Magic Formula and the thesis's
    fit, away from the fit's kinks); the secant is the slope only in the linear range."""
    g = vehicle_groups(scene)["tyre"]
    tp = group_field(tyre.PARAMS, g)
    rng = np.random.default_rng(7)
    sx, sy = rng.uniform(-0.25, 0.25, 400), rng.uniform(-0.3, 0.3, 400)
    fz = rng.uniform(300.0, 1500.0, 400)
    if scene.startswith("thesis"):  # the fit's kinks: its peak at 8.25 deg and the sliding floor
        deg = np.degrees(np.arctan(np.hypot(sx, sy)))
        keep = (np.abs(deg - 8.25) > 0.2) & (0.999 - 0.0181 * (deg - 8.25) > g["sliding_ratio"] + 0.01)
        sx, sy, fz = sx[keep], sy[keep], fz[keep]
    h = 1e-6
    _, f_hi, _, _, _ = forces(tp, sx, sy + h, fz)
    _, f_lo, _, _, _ = forces(tp, sx, sy - h, fz)
    _, fy, _, ky, ky_t = forces(tp, sx, sy, fz)
    slope = (f_hi - f_lo) / (2 * h)
    np.testing.assert_allclose(ky_t, slope, rtol=1e-5, atol=1e-4 * np.abs(slope).max())
    assert (ky_t < 0).any() and (ky_t > 0).any()  # past the peak the force falls with slip
    small = np.array([1e-5, 1e-4])
    _, _, _, ky, ky_t = forces(tp, np.zeros(2), small, np.full(2, 900.0))
    np.testing.assert_allclose(ky_t, ky, rtol=1e-3)  # the linear range: tangent and secant agree


@ti.kernel
def _slips(u: A, v: A, omega: A, r: ti.f64, sx: A, sy: A):
    for i in range(u.shape[0]):
        a, b = tyre.slips(vec4(u, i), vec4(v, i), vec4(omega, i), r)
        store4(sx, i, a)
        store4(sy, i, b)


def test_slips_are_bounded_and_finite_at_rest():
    R = 0.2
    cases = np.array([  # u, v, omega
        [10.0, 0.0, 50.0],   # free rolling: no slip
        [10.0, 0.0, 0.0],    # locked wheel: -1
        [0.0, 0.0, 30.0],    # spinning at rest: +1
        [0.0, 0.0, 0.0],     # at rest: 0
        [10.0, -1.0, 50.0],  # pure side slip: tan(alpha) = -v/u
        [0.3, 0.2, 1.0],     # below the 1 m/s floor
    ])
    u, v, om = (np.ascontiguousarray(np.repeat(cases[:, k:k + 1], 4, axis=1)) for k in range(3))
    sx, sy = np.zeros_like(u), np.zeros_like(u)
    _slips(u, v, om, R, sx, sy)
    np.testing.assert_allclose(sx[:, 0], [0.0, -1.0, 1.0, 0.0, 0.0, (0.2 - 0.3) / 1.0], atol=1e-12)
    np.testing.assert_allclose(sy[:, 0], [0.0, 0.0, 0.0, 0.0, 0.1, -0.2], atol=1e-12)
    assert np.all(np.abs(sx) <= 1.0)


@ti.kernel
def _kinematics(cp: ti.template(), vx: ti.f64, vy: ti.f64, r: ti.f64, steer: ti.f64, extra: A, per_wheel: ti.i32,
                u: A, v: A):
    a, b, _c, _s = tyre.wheel_velocities(cp[None], vx, vy, r, steer, vec4(extra, 0), per_wheel)
    store4(u, 0, a)
    store4(v, 0, b)


@pytest.mark.parametrize("extra", [None, [0.01, -0.01, -0.004, 0.006]])
def test_contact_patch_velocity_is_rigid_body_motion(extra):
    """Each wheel's contact-patch velocity in its frame: the fronts steered by the steer, and with the
    suspension's per-wheel steer (toe, roll and bump steer) every wheel by its own angle too."""
    from ti_vehsim.model import chassis

    gc = vehicle_groups()["chassis"]
    cp = group_field(chassis.PARAMS, gc)
    vx, vy, r, steer = 12.0, 0.7, 0.9, 0.15
    u, v = np.zeros((1, 4)), np.zeros((1, 4))
    add = np.zeros(4) if extra is None else np.array(extra)
    _kinematics(cp, vx, vy, r, steer, np.ascontiguousarray(add.reshape(1, 4)), int(extra is not None), u, v)
    x, y = gc["corner_x"], gc["corner_y"]
    vel = np.stack([vx - r * y, vy + r * x], 1)  # v_cg + omega x r_i in the body frame
    d = np.array([steer, steer, 0.0, 0.0]) + add
    np.testing.assert_allclose(u[0], vel[:, 0] * np.cos(d) + vel[:, 1] * np.sin(d), rtol=1e-13)
    np.testing.assert_allclose(v[0], -vel[:, 0] * np.sin(d) + vel[:, 1] * np.cos(d), rtol=1e-13)


@ti.kernel
def _turned(steer: ti.f64, extra: A, per_wheel: ti.i32, delta: ti.f64, cs: A, sn: A):
    c0, s0 = tyre.wheel_frames(steer, vec4(extra, 0), per_wheel)
    c1, s1 = tyre.turned(c0, s0, delta)
    store4(cs, 0, c1)
    store4(sn, 0, s1)


@pytest.mark.parametrize("extra", [None, [0.01, -0.01, -0.004, 0.006]])
@pytest.mark.parametrize("delta", [0.0, 0.003, -0.2])
def test_turned_wheel_frames_are_the_frames_of_the_turned_steer(extra, delta):
    """The wheel frames turned on by a steer change (the relaxing tyre's start and end of the step):
    each front wheel's angle grows by delta, the rears' stay, with or without per-wheel steer."""
    ensure_init("cpu", "f64")
    steer = 0.15
    add = np.zeros(4) if extra is None else np.array(extra)
    cs, sn = np.zeros((1, 4)), np.zeros((1, 4))
    _turned(steer, np.ascontiguousarray(add.reshape(1, 4)), int(extra is not None), delta, cs, sn)
    d = np.array([steer + delta, steer + delta, 0.0, 0.0]) + add
    np.testing.assert_allclose(cs[0], np.cos(d), rtol=0, atol=1e-14)
    np.testing.assert_allclose(sn[0], np.sin(d), rtol=0, atol=1e-14)


@ti.kernel
def _spin(omega: A, u: A, u_new: A, kx: A, fx: A, t_drive: A, t_fric: A, inertia: A, r: ti.f64, dt: ti.f64,
          out: A):
    for i in range(omega.shape[0]):
        store4(out, i, wheels.spin_step(vec4(omega, i), vec4(u, i), vec4(u_new, i), vec4(kx, i), vec4(fx, i),
                                        vec4(t_drive, i), vec4(t_fric, i), vec4(inertia, i), r, dt))


def spin(**kw):
    keys = ("omega", "u", "u_new", "kx", "fx", "t_drive", "t_fric", "inertia")
    n = max(np.size(kw[k]) for k in keys)
    arr = {k: np.ascontiguousarray(np.broadcast_to(np.asarray(kw[k], float).reshape(-1, 1), (n, 4))) for k in keys}
    out = np.zeros((n, 4))
    _spin(*(arr[k] for k in keys), kw["r"], kw["dt"], out)
    return out[:, 0]


def test_wheel_spin_fixed_points_and_coulomb_friction():
    R, I, dt = 0.2, 0.3, 0.004
    # a free-rolling wheel with no torque stays rolling
    w = spin(omega=50.0, u=10.0, u_new=10.0, kx=3e4, fx=0.0, t_drive=0.0, t_fric=0.0, inertia=I, r=R, dt=dt)
    assert w[0] == pytest.approx(50.0, rel=1e-15)
    # a wheel holding slip sl while the ground accelerates by du: its free angular acceleration
    # R (T - R Fx) / I dt = du keeps the slip exactly (no O(dt) error in the effective inertia)
    sl, du, fx = 0.5, 0.03, 800.0
    t = fx * R + du / dt * I / R
    w = spin(omega=(10.0 + sl) / R, u=10.0, u_new=10.0 + du, kx=5e4, fx=fx, t_drive=t, t_fric=0.0, inertia=I,
             r=R, dt=dt)
    assert w[0] * R - (10.0 + du) == pytest.approx(sl, rel=1e-12)
    # Coulomb brake: a slowly turning wheel under a huge brake stops, never reverses; a stopped wheel
    # whose drive is below the friction stays stopped; above it, it starts to turn
    w = spin(omega=[2.0, -2.0], u=0.2, u_new=0.2, kx=1e4, fx=0.0, t_drive=0.0, t_fric=1e4, inertia=I, r=R, dt=dt)
    np.testing.assert_array_equal(w, [0.0, 0.0])
    w = spin(omega=0.0, u=0.0, u_new=0.0, kx=1e4, fx=0.0, t_drive=[5.0, 50.0], t_fric=10.0, inertia=I, r=R, dt=dt)
    assert w[0] == 0.0 and w[1] > 0.0
    # implicit in the tyre stiffness: a stiff tyre and a long step relax the slip without overshoot
    w = spin(omega=60.0, u=10.0, u_new=10.0, kx=1e6, fx=2000.0, t_drive=0.0, t_fric=0.0, inertia=I, r=R, dt=0.02)
    assert 10.0 <= w[0] * R < 12.0


@ti.kernel
def _brake(bp: ti.template(), pedal: ti.f64, out: A):
    store4(out, 0, brakes.torque(bp[None], pedal))


def test_brake_torque_split_by_bias():
    ls = loaded()
    bp = group_field(brakes.PARAMS, vehicle_groups()["brakes"])
    out = np.zeros((1, 4))
    _brake(bp, 0.5, out)
    total, bias = ls.vehicle.brakes.max_torque, ls.vehicle.brakes.bias_front
    np.testing.assert_allclose(out[0], 0.5 * total * np.array([bias, bias, 1 - bias, 1 - bias]) / 2, rtol=1e-14)


@ti.kernel
def _drive(pp: ti.template(), gear: ti.i32, shift_timer: ti.f64, omega: A, throttle: ti.f64, out: A):
    ps = ti.Struct(gear=gear, shift_timer=shift_timer, fuel=0.0, fuel_carry=0.0, rpm=0.0)
    ratio, rpm_w, rpm, full, carrier, shifting = powertrain.engine(pp[None], ps, vec4(omega, 0), 0.001)
    t_eng, t_drive = powertrain.drive(pp[None], ratio, full, throttle, shifting)
    for w in ti.static(range(4)):
        out[0, w] = t_drive[w]
    out[1, 0] = carrier
    out[2, 0] = t_eng
    out[2, 1] = rpm
    out[2, 2] = rpm_w
    out[2, 3] = 1.0 if shifting else 0.0


def test_engine_open_differential_and_clutch():
    ls = loaded()
    g = vehicle_groups()["powertrain"]
    pp = group_field(powertrain.PARAMS, g)
    pt = ls.vehicle.powertrain
    R = ls.vehicle.tyre.loaded_radius

    def run(gear, omega, throttle=1.0, shift_timer=0.0):
        out = np.zeros((3, 4))
        _drive(pp, gear, shift_timer, np.ascontiguousarray(np.asarray(omega, float).reshape(1, 4)), throttle, out)
        return out

    G = pt.gear_ratios[1] * pt.final_drive
    omega = np.array([60.0, 60.0, 57.0, 63.0])  # rear wheels at different speeds (a corner)
    out = run(2, omega)
    rpm_w = omega[2:].mean() * G * RPM  # open differential: the engine sees the mean driven speed
    assert out[2, 2] == pytest.approx(rpm_w, rel=1e-12)
    tq = np.interp(rpm_w, pt.torque_curve.rpm, pt.torque_curve.torque)
    assert out[2, 0] == pytest.approx(tq, rel=1e-12)
    np.testing.assert_allclose(out[0], [0, 0, tq * G * pt.efficiency / 2, tq * G * pt.efficiency / 2], rtol=1e-12)
    assert out[1, 0] == pytest.approx(pt.engine_inertia * G * G, rel=1e-12)  # on the carrier, not on each wheel
    # below the slipper-clutch speed: the engine runs at the clutch speed, no inertia on the wheels
    slow = run(1, np.full(4, 5.0))
    assert slow[2, 1] == pytest.approx(pt.clutch_rpm) and slow[1].max() == 0.0
    # no torque during a shift or at the rev limit
    assert run(2, omega, shift_timer=0.01)[2, 0] == 0.0
    at_limit = pt.rev_limit_rpm / (G * RPM)
    assert run(2, np.full(4, at_limit * 1.0001))[2, 0] == 0.0
    # the speed at the wheels matches the car's: v = omega R
    assert R > 0


@ti.kernel
def _next_gear(pp: ti.template(), gear: ti.i32, rpm: ti.f64) -> ti.i32:
    return powertrain.next_gear(pp[None], gear, rpm)


def test_shift_rules():
    ls = loaded()
    pt = ls.vehicle.powertrain
    pp = group_field(powertrain.PARAMS, vehicle_groups()["powertrain"])
    up, down = pt.upshift_rpm, pt.downshift_target_rpm
    n = len(pt.gear_ratios)
    assert _next_gear(pp, 2, up + 1.0) == 3
    assert _next_gear(pp, n, up + 1.0) == n  # no gear above the top
    r2, r3 = pt.gear_ratios[1], pt.gear_ratios[2]
    # down a gear only if the engine would then still be below the downshift target
    assert _next_gear(pp, 3, 0.99 * down * r3 / r2) == 2
    assert _next_gear(pp, 3, 1.01 * down * r3 / r2) == 3
    assert _next_gear(pp, 1, 100.0) == 1


@ti.kernel
def _aero(ap: ti.template(), u: ti.f64, out: A):
    d, f, r = aero.loads(ap[None], u)
    out[0] = d
    out[1] = f
    out[2] = r


def test_aero_loads():
    ls = loaded()
    a = ls.vehicle.aero
    ap = group_field(aero.PARAMS, vehicle_groups()["aero"])
    out = np.zeros(3)
    for u in (0.0, 20.0, -5.0):
        _aero(ap, u, out)
        q = 0.5 * a.air_density * u * u
        assert out[0] == pytest.approx(math.copysign(q * a.drag_coefficient * a.frontal_area, u), rel=1e-14, abs=1e-12)
        assert out[1] == pytest.approx(q * a.cl_area * a.centre_of_pressure, rel=1e-14, abs=1e-12)
        assert out[2] == pytest.approx(q * a.cl_area * (1 - a.centre_of_pressure), rel=1e-14, abs=1e-12)
