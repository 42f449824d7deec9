"""Probe tests of the ride, chassis, road, driver, checks and metrics subsystems: each ti.func on a few
inputs through a small kernel, against closed forms written out here."""

import math

import numpy as np
import pytest
import taichi as ti
from scipy import signal

from probe import group_field, loaded, store4, vec4, vehicle_groups
from ti_vehsim.engine.batch import ensure_init
from ti_vehsim.model import chassis, driver, measure, ride, road
from ti_vehsim.model.codes import SlipLimiter
from ti_vehsim.model.maths import G
from ti_vehsim.model.road import ISO8608_GD, RoadFields

A = ti.types.ndarray()
_RIDE_STATE = ti.types.struct(z=ti.f64, vz=ti.f64, roll=ti.f64, roll_rate=ti.f64, pitch=ti.f64, pitch_rate=ti.f64,
                              zu=ti.types.vector(4, ti.f64), vzu=ti.types.vector(4, ti.f64))


@pytest.fixture(autouse=True)
def _f64():
    """Every kernel here runs in f64: initialised before each test, which may run on its own."""
    ensure_init("cpu", "f64")


@ti.kernel
def _ride(cp: ti.template(), rp: ti.template(), heave: ti.f64, roll_m: ti.f64, pitch_m: ti.f64, m_s: ti.f64,
          dt: ti.f64, n: ti.i32, out: A):
    rs = _RIDE_STATE(z=0.0, vz=0.0, roll=0.0, roll_rate=0.0, pitch=0.0, pitch_rate=0.0,
                     zu=ti.Vector([0.0, 0.0, 0.0, 0.0]), vzu=ti.Vector([0.0, 0.0, 0.0, 0.0]))
    zr = ti.Vector([0.0, 0.0, 0.0, 0.0])
    ti.loop_config(serialize=True)  # a top-level loop is parallel in Taichi: this one is a time loop
    for _ in range(n):
        fz, contact = ride.tyre_load(rp[None], rs.zu, rs.vzu, zr, zr)
        ride.ride_step(cp[None], rp[None], rs, contact, zr, zr, ti.Vector([heave, roll_m, pitch_m]), zr, m_s, dt)
    out[0] = rs.z
    out[1] = rs.roll
    out[2] = rs.pitch
    for w in ti.static(range(4)):
        out[3 + w] = rs.zu[w]


@pytest.mark.parametrize("bars", [(0.0, 0.0), (30000.0, 12000.0)])
def test_ride_settles_on_springs_and_tyres_in_series(bars):
    """A constant heave force, roll moment and pitch moment on the body: after the transient the body's
    static deflection is that of the suspension and tyre springs in series at each corner, with each
    axle's anti-roll bar (K_bar / t^2 between its two suspension deflections), solved here as a linear
    static problem (4 wheels, 3 body coordinates)."""
    groups = vehicle_groups("thesis_rig_step")
    c, r = groups["chassis"], dict(groups["ride"])
    tracks = np.abs(np.asarray(c["corner_y"]) - np.asarray(c["corner_y"])[[1, 0, 3, 2]])
    r["bar_rate"] = np.repeat(bars, 2) / tracks ** 2
    cp, rp = group_field(chassis.PARAMS, c), group_field(ride.PARAMS, r)
    m_s = c["sprung_mass"]
    F = np.array([-800.0, 150.0, -200.0])  # heave force, roll moment, pitch moment
    out = np.zeros(7)
    _ride(cp, rp, F[0], F[1], F[2], m_s, 0.002, 8000, out)
    ks = np.diag(np.asarray(r["spring_rate"], float))
    for i, j in ((0, 1), (2, 3)):  # the bar: energy k_b (d_i - d_j)^2 / 2
        kb = r["bar_rate"][i]
        ks[np.ix_([i, j], [i, j])] += kb * np.array([[1.0, -1.0], [-1.0, 1.0]])
    J = np.stack([np.ones(4), c["corner_y"], -np.asarray(c["corner_x"])], 1)
    Kg = -m_s * G * c["cg_height"] * np.diag([0.0, 1.0, 1.0])  # gravity on a rolled/pitched body
    K = np.block([[ks + r["tyre_rate"] * np.eye(4), -ks @ J], [-J.T @ ks, J.T @ ks @ J + Kg]])
    x = np.linalg.solve(K, np.concatenate([np.zeros(4), F]))
    np.testing.assert_allclose(out[:3], x[4:], rtol=1e-6)
    np.testing.assert_allclose(out[3:], x[:4], rtol=1e-6, atol=1e-12)


@ti.kernel
def _tyre_load(rp: ti.template(), zu: A, vzu: A, zr: A, zr_dot: A, fz: A, on: A):
    for i in range(zu.shape[0]):
        f, c = ride.tyre_load(rp[None], vec4(zu, i), vec4(vzu, i), vec4(zr, i), vec4(zr_dot, i))
        store4(fz, i, f)
        store4(on, i, c)


def test_a_tyre_pushes_but_never_pulls():
    r = vehicle_groups()["ride"]
    rp = group_field(ride.PARAMS, r)
    zu = np.array([[0.0] * 4, [0.01] * 4, [1.0] * 4])  # static, lifted 10 mm, lifted 1 m
    z = np.zeros_like(zu)
    fz, on = np.zeros_like(zu), np.zeros_like(zu)
    _tyre_load(rp, zu, z, z, z, fz, on)
    np.testing.assert_allclose(fz[0], r["static_tyre_load"], rtol=1e-14)
    np.testing.assert_allclose(fz[1], np.maximum(np.asarray(r["static_tyre_load"]) - r["tyre_rate"] * 0.01, 0.0))
    assert (fz[2] == 0.0).all() and (on[2] == 0.0).all() and (on[0] == 1.0).all()


@ti.kernel
def _planar(cp: ti.template(), start: ti.template(), fx: A, fy: A, drag: ti.f64, mass: ti.f64, dt: ti.f64,
            n: ti.i32, out: A):
    cs = start[None]
    ti.loop_config(serialize=True)
    for _ in range(n):
        chassis.planar_step(cp[None], cs, vec4(fx, 0), vec4(fy, 0), drag, mass, 1.0, 0.0, dt)
    out[0] = cs.vx
    out[1] = cs.vy
    out[2] = cs.yaw_rate
    out[3] = cs.x
    out[4] = cs.distance


def test_planar_chassis_newton_and_euler():
    c = vehicle_groups()["chassis"]
    cp = group_field(chassis.PARAMS, c)
    m, dt, n = 280.0, 0.001, 1000
    out = np.zeros(5)
    start = group_field(chassis.STATE, {**chassis.STATE.zeros(), "vx": 10.0})
    # a pure longitudinal force (equal at every wheel, no moment): v = v0 + (F - D) t / m, and the
    # second-order position is the exact x = v0 t + a t^2 / 2 (so is the distance travelled)
    fx = np.full((1, 4), 100.0)
    _planar(cp, start, fx, np.zeros((1, 4)), 40.0, m, dt, n, out)
    a = (400.0 - 40.0) / m
    t = n * dt
    assert out[0] == pytest.approx(10.0 + a * t, rel=1e-12)
    assert out[3] == pytest.approx(10.0 * t + 0.5 * a * t * t, rel=1e-12)
    assert out[4] == pytest.approx(out[3], rel=1e-12)
    assert out[1] == 0.0 and out[2] == 0.0
    # a lateral force at the front axle only: yaw moment a F, yaw rate a F t / Iz (short, so the
    # sideslip coupling stays second order)
    fy = np.array([[50.0, 50.0, 0.0, 0.0]])
    _planar(cp, start, np.zeros((1, 4)), fy, 0.0, m, dt, 10, out)
    assert out[2] == pytest.approx(c["corner_x"][0] * 100.0 * 10 * dt / c["yaw_inertia"], rel=1e-12)


@ti.kernel
def _end_forces(cp: ti.template(), start: ti.template(), dfx: A, dfy: A, kxu: A, kyv: A, cw: A, sw: A,
                mass: ti.f64, dt: ti.f64, out: A):
    for _ in range(1):
        cs = start[None]
        chassis.end_of_step_forces(cp[None], cs, vec4(dfx, 0), vec4(dfy, 0), vec4(kxu, 0), vec4(kyv, 0),
                                   vec4(cw, 0), vec4(sw, 0), mass, dt)
        out[0] = cs.vx
        out[1] = cs.vy
        out[2] = cs.yaw_rate


def test_end_of_step_forces_are_half_the_force_change_on_every_axis():
    """The trapezoid's second half: each tyre's force change over the step (wheel frame, the fronts
    steered by 0.2 rad) turned into the body frame, half of it on surge, sway and yaw; and linearly
    implicit: with a huge stiffness the change is the one that cancels the force change, not more."""
    c = vehicle_groups()["chassis"]
    cp = group_field(chassis.PARAMS, c)
    m, dt, delta = 280.0, 0.004, 0.2
    row = lambda *v: np.array([v], float)  # noqa: E731
    cw, sw = row(math.cos(delta), math.cos(delta), 1.0, 1.0), row(math.sin(delta), math.sin(delta), 0.0, 0.0)
    dfx, dfy = row(30.0, -20.0, 80.0, 60.0), row(150.0, 120.0, -40.0, 90.0)
    zero = np.zeros((1, 4))
    start = group_field(chassis.STATE, {**chassis.STATE.zeros(), "vx": 12.0, "vy": 0.3, "yaw_rate": 0.5})
    out = np.zeros(3)
    _end_forces(cp, start, dfx, dfy, zero, zero, cw, sw, m, dt, out)
    fxb, fyb = dfx * cw - dfy * sw, dfx * sw + dfy * cw
    x, y = np.asarray(c["corner_x"]), np.asarray(c["corner_y"])
    assert out[0] == pytest.approx(12.0 + 0.5 * dt * fxb.sum() / m, rel=1e-14)
    assert out[1] == pytest.approx(0.3 + 0.5 * dt * fyb.sum() / m, rel=1e-14)
    assert out[2] == pytest.approx(0.5 + 0.5 * dt * (x * fyb - y * fxb).sum() / c["yaw_inertia"], rel=1e-14)
    # stiff tyres (dFy/dv = 1e12 N s/m each): the sway change tends to the one whose own force change
    # cancels the imposed one, sum(dFy_b) / sum(k cos^2) (to within 1 / (h K)), and likewise the others
    k = np.full((1, 4), 1e12)
    _end_forces(cp, start, dfx, dfy, zero, k, cw, sw, m, dt, out)
    assert out[1] - 0.3 == pytest.approx(fyb.sum() / (k * cw * cw).sum(), rel=1e-5)
    assert out[2] - 0.5 == pytest.approx((x * fyb - y * fxb).sum() / (k * x * x).sum(), rel=1e-5)
    assert out[0] - 12.0 == pytest.approx(fxb.sum() / (k * sw * sw).sum(), rel=1e-5)


@ti.kernel
def _limit(target: A, slip: A, model: ti.i32, max_slip: ti.f64, aggr: ti.f64, out: A):
    for i in range(target.shape[0]):
        out[i] = driver.slip_limit(target[i], slip[i], model, max_slip, aggr)


def test_slip_limiters_of_the_thesis():
    t = np.array([1.0, 1.0, 0.6, 0.0, 1.0])
    slip = np.array([5.0, 10.0, 12.0, 20.0, 40.0])
    out = np.zeros(5)
    _limit(t, slip, int(SlipLimiter.exponential), 8.0, 120.0, out)
    want = np.where(slip > 8.0, t * (8.0 / slip) ** (0.02 * 120.0), t)
    np.testing.assert_allclose(out, np.clip(want, 0, 1), rtol=1e-12)
    _limit(t, slip, int(SlipLimiter.linear), 8.0, 5.0, out)  # 5 % of pedal per degree over the limit
    np.testing.assert_allclose(out, np.clip(np.where(slip > 8.0, t - 0.05 * (slip - 8.0), t), 0, 1), rtol=1e-12)
    _limit(t, slip, int(SlipLimiter.off), 8.0, 120.0, out)
    np.testing.assert_array_equal(out, t)


@ti.kernel
def _rate(cur: ti.f64, target: ti.f64, max_a: ti.f64, rate: ti.f64, dt: ti.f64) -> ti.f64:
    return driver.rate_limit(cur, target, max_a, rate, dt)


def test_steering_is_rate_and_angle_limited():
    assert _rate(0.0, 1.0, 0.5, 2.0, 0.01) == pytest.approx(0.02)
    assert _rate(0.49, 1.0, 0.5, 2.0, 0.01) == pytest.approx(0.5)
    assert _rate(0.0, -0.001, 0.5, 2.0, 0.01) == pytest.approx(-0.001)


def _path_fields(x, y, closed):
    from ti_vehsim.model.path import PathArrays, PathFields

    n = len(x)
    pf = PathFields(ti.f64, n, 1)
    pa = PathArrays(x=x, y=y, curvature=np.zeros(n), w=np.full(n, 3.0), ds=float(np.hypot(x[1] - x[0], y[1] - y[0])),
                    closed=closed, length=0.0, bounds=np.zeros(0), sector_bounds=np.zeros(2))
    pxy = pf.padded_xy(pa)
    pf.x.from_numpy(pxy[0])
    pf.y.from_numpy(pxy[1])
    pf.n[None] = n
    pf.ds[None] = pa.ds
    pf.closed[None] = int(closed)
    return pf


@ti.kernel
def _pursuit(pf: ti.template(), dp: ti.template(), idx: ti.i32, x: ti.f64, y: ti.f64, yaw: ti.f64, speed: ti.f64,
             wheelbase: ti.f64) -> ti.f64:
    return driver.pure_pursuit(pf, dp[None], idx, x, y, ti.cos(yaw), ti.sin(yaw), speed, wheelbase)


def test_pure_pursuit_steers_onto_the_arc_through_its_target():
    """On a circle of radius R that the car starts on, tangent to it, the pure-pursuit arc is the
    circle itself: steer = atan(L / R); on a straight ahead, zero."""
    g = vehicle_groups()["driver"]
    dp = group_field(driver.PARAMS, g)
    R, L = 30.0, 1.53
    th = np.linspace(0, 2 * np.pi, 1200, endpoint=False)
    pf = _path_fields(R * np.sin(th), R * (1 - np.cos(th)), True)
    assert _pursuit(pf, dp, 0, 0.0, 0.0, 0.0, 15.0, L) == pytest.approx(math.atan(L / R), rel=1e-6)
    line = _path_fields(np.arange(400) * 0.5, np.zeros(400), False)
    assert _pursuit(line, dp, 10, 5.0, 0.0, 0.0, 15.0, L) == pytest.approx(0.0, abs=1e-15)


def _road(scene, overrides=None):
    from ti_vehsim.model.road import scene_arrays

    ls = loaded(scene, overrides)
    rf = RoadFields(ti.f64)
    ra = scene_arrays(ls.scene)
    rf.at[None], rf.frequency[None], rf.wavelength[None], rf.ramp[None] = ra["at"], ra["frequency"], ra["wavelength"], ra["ramp"]
    rf.band_amp.from_numpy(ra["band_amp"])
    rf.band_n.from_numpy(ra["band_n"])
    rf.side_mask[None] = list(ra["side_mask"])
    groups = P_lane(ls)
    return rf, group_field(road.PARAMS, groups["road"]), ls


def P_lane(ls):
    from ti_vehsim.engine import params as P

    return P.lane_params(ls.vehicle, ls.scene)


@ti.kernel
def _heights(rp: ti.template(), rf: ti.template(), s: A, t: ti.f64, out: A):
    for i in range(s.shape[0]):
        store4(out, i, road.heights(rp[None], rf, s[i], t, ti.Vector([0.0, 0.0, -1.5, -1.5])))


def test_iso8608_road_has_its_class_psd_and_depends_only_on_its_seed():
    rf, rp, ls = _road("fs_accel_75m", {"road.profile": "iso8608", "road.roughness_class": "C", "road.seed": 5})
    ds = 0.05
    s = np.arange(0.0, 4000.0, ds)
    z = np.zeros((len(s), 4))
    _heights(rp, rf, s, 0.0, z)
    n, psd = signal.welch(z[len(s) // 10:, 0], fs=1.0 / ds, nperseg=2 ** 15)
    band = (n > 0.05) & (n < 1.0)
    # ISO 8608: Gd(n) = Gd(n0) (n / n0)^-2, class C: Gd(0.1 /m) = 256e-6 m^3; compare the power in the band
    gd = ISO8608_GD["C"] * (n[band] / 0.1) ** -2.0  # the band only: n = 0 has no class value
    assert np.trapezoid(psd[band], n[band]) == pytest.approx(np.trapezoid(gd, n[band]), rel=0.15)
    assert np.abs(z[:, 0] - z[:, 1]).max() > 1e-3  # left and right tracks differ
    np.testing.assert_allclose(z[30:, 2], np.interp(s[30:] - 1.5, s, z[:, 0]), atol=2e-4)  # rear follows front
    rf2, rp2, _ = _road("fs_accel_75m", {"road.profile": "iso8608", "road.roughness_class": "C", "road.seed": 6})
    z2 = np.zeros_like(z)
    _heights(rp2, rf2, s, 0.0, z2)
    assert np.abs(z2[:, 0] - z[:, 0]).max() > 1e-3
    z3 = np.zeros_like(z)
    _heights(rp, rf, s, 0.0, z3)
    np.testing.assert_array_equal(z3, z)


def test_a_step_is_rounded_over_its_length():
    rf, rp, ls = _road("fs_accel_75m", {"road.profile": "step", "road.height": 0.02, "road.at": 10.0,
                                        "road.step_length": 0.1})
    s = np.array([9.0, 10.0, 10.05, 10.1, 12.0])
    z = np.zeros((5, 4))
    _heights(rp, rf, s, 0.0, z)
    np.testing.assert_allclose(z[:, 0], [0.0, 0.0, 0.01, 0.02, 0.02], atol=1e-15)


def test_understeer_regression_is_least_squares():
    rng = np.random.default_rng(1)
    x = rng.uniform(0.1, 0.5, 300)
    y = 0.8 * x + 0.3 + rng.normal(0, 0.05, 300)
    m = {"us_n": np.array([300.0]), "us_sx": np.array([x.sum()]), "us_sy": np.array([y.sum()]),
         "us_sxx": np.array([(x * x).sum()]), "us_sxy": np.array([(x * y).sum()]), "max_slip_angle": np.array([1.0]),
         "min_wheel_load": np.array([1e30]), "min_speed": np.array([3.0]), "time_off_track_carry": np.array([0.0]),
         "min_soc": np.array([1e30]), "energy_used": np.array([0.0]), "energy_recovered": np.array([0.0]),
         "peak_power": np.array([0.0]), "sim_time": np.array([10.0])}  # a combustion car: its charge never set
    out = measure.finish(m)
    assert np.isnan(out["min_soc"][0]) and np.isnan(out["energy_used"][0]) and np.isnan(out["mean_power"][0])
    assert out["understeer_gradient_deg_per_g"][0] == pytest.approx(np.polyfit(x, y, 1)[0], rel=1e-10)
    assert out["max_slip_angle"][0] == pytest.approx(math.pi / 4)
    assert np.isnan(out["min_wheel_load"][0]) and out["min_speed"][0] == 3.0
