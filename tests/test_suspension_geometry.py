"""Suspension geometry in the load path against the textbook: the lateral load transfer of each axle
split into its geometric part (through the roll centres) and its elastic part (through springs and
anti-roll bars) as Milliken's RCVD gives it, the understeer a roll-stiffness split makes on a
load-sensitive tyre, and the understeer a front camber loss in roll makes, each on the ISO 4138
steady circle against closed forms written out here."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from ti_vehsim.config.load import ConfigError, load_scene
from ti_vehsim.model import ride
from ti_vehsim.model.chassis import corners
from ti_vehsim.simulation import simulate
from conftest import SCENES

CIRCLE = SCENES / "fs_steady_circle.yaml"
F, R = "vehicle.suspension.front.", "vehicle.suspension.rear."
G = 9.80665


def _at(tr, ay_g, width=0.03):
    """The trace's samples near lateral acceleration ay_g [g], averaged."""
    return tr[np.abs(tr["ay"] / G - ay_g) < width].mean()


def _statics(v, st):
    """Steady roll of the car on springs, bars and tyres with its roll centres (the exact variant of
    RCVD eq. 18.4): unknowns the body roll phi and the moments M_f, M_r the springs and bars carry.
      body:  M_f + M_r = sum_axle Fs (h - h_rc) + m_s g (h - h_ra) phi
      axle:  M = K_s (phi - phi_t),  phi_t = (M + Fs h_rc) / K_t   (the tyres' own roll)
    with Fs the axle's sprung lateral force (measured), K_s = k t^2 / 2 + K_bar, K_t = k_t t^2 / 2.
    Returns each axle's load transfer (M + Fs h_rc) / t [N] and the roll [rad]."""
    c = corners(v)
    share = c.m_sprung / c.m_total
    h, kt = v.cg.z, v.tyre.vertical_stiffness
    h_ra = ride.roll_axis_height(v)
    axles = []
    for sus, t, fy in ((v.suspension.front, v.geometry.track_front, st["fy_fl"] + st["fy_fr"]),
                       (v.suspension.rear, v.geometry.track_rear, st["fy_rl"] + st["fy_rr"])):
        ks, kt_ax = sus.spring_rate * t * t / 2 + sus.anti_roll_bar, kt * t * t / 2
        fs = share * fy
        axles.append((ks * kt_ax / (ks + kt_ax), ks * fs * sus.roll_centre_height / (ks + kt_ax), fs, sus, t))
    moment = sum(fs * (h - sus.roll_centre_height) for _, _, fs, sus, _ in axles)
    phi = (moment + sum(cc for _, cc, *_ in axles)) / (sum(a for a, *_ in axles) - c.m_sprung * G * (h - h_ra))
    return [(a * phi - cc + fs * sus.roll_centre_height) / t for a, cc, fs, sus, t in axles], phi


def _milliken(v, ay):
    """RCVD eq. 18.4 (sprung mass, unsprung at the ground as in the ride model, gravity's roll moment
    left out): dFz = m_s ay / t [(b / L) h_rc + (h - h_ra) K / (K_f + K_r)] at each axle."""
    c = corners(v)
    kf, kr = ride.roll_stiffness(v)
    L, a, h = v.geometry.wheelbase, v.cg.x, v.cg.z
    h_ra = ride.roll_axis_height(v)
    s = v.suspension
    elastic = c.m_sprung * ay * (h - h_ra) / (kf + kr)
    return ((c.m_sprung * ay * (L - a) / L * s.front.roll_centre_height + elastic * kf) / v.geometry.track_front,
            (c.m_sprung * ay * a / L * s.rear.roll_centre_height + elastic * kr) / v.geometry.track_rear)


SETUPS = [{}, {F + "roll_centre_height": 0.04, R + "roll_centre_height": 0.08, F + "anti_roll_bar": 20000.0},
          {F + "roll_centre_height": 0.15, R + "roll_centre_height": 0.20},
          {F + "anti_roll_bar": 40000.0}, {R + "anti_roll_bar": 40000.0},
          {"vehicle.tyre.camber_stiffness": 0.8, F + "camber_roll": 0.7},
          {R + "roll_steer": 0.1}, {F + "roll_steer": 0.1}]


@pytest.fixture(scope="module")
def circle_runs():
    return simulate(CIRCLE, SETUPS, fp="f64")


def test_lateral_load_transfer_split_is_milliken(circle_runs):
    """Each axle's load transfer on the circle at 0.3, 0.5 and 0.7 g within 1.5 % of the statics of
    springs, bars, tyres, roll centres and gravity, within 6 % of RCVD's formula (which leaves out
    gravity's roll moment and the tyres' compliance under the geometric part), and the plan's front
    share of it (RCVD's, too) within 5 % of what the car does. High roll centres take load transfer out of the
    springs: less roll."""
    rolls = []
    for over, run in zip(SETUPS[:3], circle_runs[:3]):
        v = load_scene(CIRCLE, over).vehicle
        share = ride.roll_share_front(v)
        for ay_g in (0.3, 0.5, 0.7):
            st = _at(run.trace, ay_g)
            measured = [(st["fz_fr"] - st["fz_fl"]) / 2, (st["fz_rr"] - st["fz_rl"]) / 2]
            (want_f, want_r), phi = _statics(v, st)
            assert measured[0] == pytest.approx(want_f, rel=0.015), (over, ay_g)
            assert measured[1] == pytest.approx(want_r, rel=0.015), (over, ay_g)
            assert st["roll"] == pytest.approx(phi, rel=0.02)
            mf, mr = _milliken(v, st["ay"])
            assert measured[0] == pytest.approx(mf, rel=0.06) and measured[1] == pytest.approx(mr, rel=0.06)
            tf, tr = v.geometry.track_front, v.geometry.track_rear
            assert measured[0] * tf / (measured[0] * tf + measured[1] * tr) == pytest.approx(share, rel=0.05)
        rolls.append(_at(run.trace, 0.5)["roll"])
    assert rolls[2] < 0.6 * rolls[0]


def test_the_plans_roll_gradient_is_the_cars_roll_on_the_circle(circle_runs):
    """``ride.roll_gradient`` (the speed plan's body roll per unit ay, which leans its cambered wheels)
    against the roll the full car settles to on the circle at 0.3, 0.5 and 0.7 g, for every setup:
    roll centres, bars, camber and steer: within 1 %."""
    for overrides, run in zip(SETUPS, circle_runs):
        v = load_scene(CIRCLE, overrides).vehicle
        for ay_g in (0.3, 0.5, 0.7):
            st = _at(run.trace, ay_g)
            assert st["roll"] == pytest.approx(ride.roll_gradient(v) * st["ay"], rel=0.01), (overrides, ay_g)


def _lateral_force(t, alpha, fz):
    """Magic Formula lateral force at slip angle alpha and load fz, written out with numpy [N]."""
    d = t.mu_y * t.tcc * (1 + t.load_sensitivity * (fz - t.nominal_load) / t.nominal_load) * fz
    bx = t.b_y * alpha
    return d * np.sin(t.c_y * np.arctan(bx - t.e_y * (bx - np.arctan(bx))))


def _gradient(run, v, extra=None):
    """ISO 4138 understeer gradient [deg/g] of the steady single-track model on the run's own tyre
    loads: each axle's slip angle is the one at which its two tyres, at their measured (transferred)
    loads, give the axle's share of the cornering force, m_f ay and m_r ay; the steer beyond L r / v is
    alpha_f - alpha_r, fitted over 0.1-0.5 g like the metric. ``extra(st)`` is a lateral force the front
    axle loses [N]."""
    c, t = corners(v), v.tyre
    L, a = v.geometry.wheelbase, v.cg.x
    m_f, m_r = c.m_total * (L - a) / L, c.m_total * a / L
    ays = np.linspace(0.12, 0.48, 7)
    ex = []
    for ay_g in ays:
        st = _at(run.trace, ay_g)
        lost = extra(st) if extra else 0.0
        af = brentq(lambda x: _lateral_force(t, x, st["fz_fl"]) + _lateral_force(t, x, st["fz_fr"])
                    - m_f * st["ay"] - lost, 0.0, 0.2)
        ar = brentq(lambda x: _lateral_force(t, x, st["fz_rl"]) + _lateral_force(t, x, st["fz_rr"])
                    - m_r * st["ay"], 0.0, 0.2)
        ex.append(af - ar)
    return math.degrees(np.polyfit(ays, ex, 1)[0])


def test_more_front_roll_stiffness_understeers_as_the_tyre_load_sensitivity_says(circle_runs):
    """A 40 kN m/rad front bar against the same bar at the rear: the front axle takes more of the load
    transfer and, on a tyre whose cornering stiffness grows less than in proportion to its load, loses
    cornering stiffness: more understeer. The change of the gradient within 20 % of the steady
    single-track model's on the measured loads (0.051 against 0.043 deg/g), and the classic order:
    front bar > none > rear bar."""
    k = "understeer_gradient_deg_per_g"
    base, front, rear = circle_runs[0], circle_runs[3], circle_runs[4]
    assert front.metrics[k] > base.metrics[k] > rear.metrics[k]
    model = front.metrics[k] - rear.metrics[k]
    vf, vr = (load_scene(CIRCLE, o).vehicle for o in SETUPS[3:5])
    steady = _gradient(front, vf) - _gradient(rear, vr)
    assert model > 0.02 and model == pytest.approx(steady, rel=0.2)


def test_front_camber_lost_in_roll_understeers_by_the_camber_thrust(circle_runs):
    """Front wheels that lean with 0.7 of the body roll on a tyre of camber stiffness 0.8 / rad lose the
    camber thrust k Fz 0.7 phi against the turn: the understeer gradient grows by what the steady
    single-track model gives with that force lost at the front (0.029 deg/g)."""
    k = "understeer_gradient_deg_per_g"
    base, cam = circle_runs[0], circle_runs[5]
    v = load_scene(CIRCLE, SETUPS[5]).vehicle

    def thrust(st):
        return 0.8 * 0.7 * st["roll"] * (st["fz_fl"] + st["fz_fr"])

    want = _gradient(cam, v, thrust) - _gradient(cam, v)
    assert cam.metrics[k] - base.metrics[k] == pytest.approx(want, rel=0.2)
    assert want > 0.015


def test_camber_channel_on_a_steady_corner_is_static_less_camber_roll_times_roll(circle_runs):
    """The trace's camber_* (top of the wheel out +) on the circle: fronts that lean with 0.7 of the
    body roll, rears that stay upright. In a left-hand turn the body rolls to the right (left side up,
    roll > 0) and leans the front wheels with it: their inclination to the road (top to the car's
    left +, i.e. +camber on a left wheel, -camber on a right one) changes by -0.7 x roll, so the outer
    (right) front wheel's top leans out (positive camber), the inner one's in."""
    run = circle_runs[5]
    tr = run.trace[(run.trace["t"] > 5.0) & (run.trace["ay"] / G > 0.3)]  # well into the corner, rolled
    assert len(tr) > 100 and tr["roll"].min() > 0.004
    side = {"fl": 1.0, "fr": -1.0, "rl": 1.0, "rr": -1.0}
    for w, gain in (("fl", 0.7), ("fr", 0.7), ("rl", 0.0), ("rr", 0.0)):
        lean = side[w] * tr[f"camber_{w}"]  # the FS car's static camber is 0
        np.testing.assert_allclose(lean, -gain * tr["roll"], rtol=0, atol=1e-9, err_msg=w)
    assert (tr["camber_fr"] > 0.002).all() and (tr["camber_fl"] < -0.002).all()


def test_camber_channel_is_the_static_camber_plus_bump_on_a_straight():
    """On the acceleration straight: with no camber gains each wheel's camber_* is its axle's static
    camber (-2 deg front, -1 deg rear, negative = top in, the sign of static_camber_deg) throughout; with
    camber_bump it moves by camber_bump x the axle's mean suspension compression, written out here from
    the traced wheel-centre, heave, roll and pitch channels (the car squats: the front extends)."""
    static = {F + "static_camber_deg": -2.0, R + "static_camber_deg": -1.0}
    gains = {F + "camber_bump": -8.0, R + "camber_bump": -5.0, F + "camber_roll": 0.5, R + "camber_roll": 0.3}
    none = {k: 0.0 for k in gains}
    scene = SCENES / "fs_accel_75m.yaml"
    plain, bumped = simulate(scene, [{**static, **none}, {**static, **gains}], fp="f64")
    want = {"fl": -2.0, "fr": -2.0, "rl": -1.0, "rr": -1.0}
    assert len(plain.trace) > 100
    for w, deg in want.items():
        np.testing.assert_allclose(plain.trace[f"camber_{w}"], math.radians(deg), rtol=0, atol=1e-6, err_msg=w)
    v = load_scene(scene, {**static, **gains}).vehicle
    tr = bumped.trace
    heave = {axle: _compression(bumped, v, (axle + "l", axle + "r"), -1.0, 1e9) for axle in "fr"}
    assert np.ptp(heave["f"]) > 1e-3  # millimetres of travel: a wrong gain or sign shows
    for w, deg in want.items():
        axle, s = w[0], (1.0 if w[1] == "l" else -1.0)
        susp = v.suspension.front if axle == "f" else v.suspension.rear
        expect = math.radians(deg) + susp.camber_bump * heave[axle] - s * susp.camber_roll * tr["roll"]
        np.testing.assert_allclose(tr[f"camber_{w}"], expect, rtol=0, atol=1e-9, err_msg=w)


def test_roll_steer_changes_the_understeer_by_the_steer_it_adds(circle_runs):
    """Linear steady cornering: the front steer beyond L r / v is alpha_f - alpha_r + delta_r - delta_f(geometry);
    a rear axle that steers 0.1 x the roll into the turn adds 0.1 (d phi / d ay) to the understeer
    gradient, the same at the front takes it off (the roll gradient measured on the run)."""
    k = "understeer_gradient_deg_per_g"
    base, rear, front = circle_runs[0], circle_runs[6], circle_runs[7]
    for run, sign in ((rear, 1.0), (front, -1.0)):
        tr = run.trace[(run.trace["ay"] / G > 0.1) & (run.trace["ay"] / G < 0.5)]
        roll_gradient = math.degrees(np.polyfit(tr["ay"] / G, tr["roll"], 1)[0])  # deg/g
        assert run.metrics[k] - base.metrics[k] == pytest.approx(sign * 0.1 * roll_gradient, rel=0.1)


def test_toe_costs_the_drag_of_its_slip_angles(write_scene):
    """1 deg of toe-in on every wheel, straight at 15 m/s: each tyre runs at 1 deg of slip, its lateral
    force C tau pointing back by sin(tau): the drive force must rise by sum C_i tau^2 (the left and right
    lateral forces cancel)."""
    man = {"initial_speed": 15.0, "sectors": [{"steer": "line", "speed": 15.0, "exit": {"kind": "time", "value": 3.0}}]}
    scene = write_scene("toe", manoeuvre=man, trace_hz=100.0)
    toe = {F + "toe_deg": 1.0, R + "toe_deg": 1.0}
    base, toed = simulate(scene, [{}, toe], fp="f64")
    v = load_scene(scene, toe).vehicle
    st0, st = (r.trace[r.trace["t"] > 2.0].mean() for r in (base, toed))
    tau = math.radians(1.0)
    t = v.tyre
    c = sum(t.b_y * t.c_y * t.mu_y * (1 + t.load_sensitivity * (st[f"fz_{w}"] - t.nominal_load) / t.nominal_load)
            * st[f"fz_{w}"] for w in ("fl", "fr", "rl", "rr"))  # cornering stiffness B C D of each tyre
    rise = (st["fx_rl"] + st["fx_rr"]) - (st0["fx_rl"] + st0["fx_rr"])
    assert rise == pytest.approx(c * tau * tau, rel=0.1)
    assert abs(st["vy"]) < 1e-3 and abs(st["yaw_rate"]) < 1e-4  # symmetric: it runs straight


def _compression(run, v, wheels, t0, t1):
    """The wheels' mean suspension compression (wheel centre up relative to the body corner) for
    t0 < t < t1 [m]."""
    c = corners(v)
    tr = run.trace[(run.trace["t"] > t0) & (run.trace["t"] < t1)]
    idx = {"fl": 0, "fr": 1, "rl": 2, "rr": 3}
    return np.mean([tr[f"zu_{w}"] - (tr["z"] + c.yc[idx[w]] * tr["roll"] - c.xc[idx[w]] * tr["pitch"])
                    for w in wheels], 0)


def test_anti_squat_and_anti_dive_take_the_load_transfer_out_of_the_springs(write_scene):
    """100 % anti-squat: the rear links carry the whole traction load transfer, the rear springs none
    (the rear does not squat); 50 %: half of it. The same for anti-dive under braking at the front.
    Without aero: drag's load transfer goes through no tyre, and downforce moves the springs too."""
    still = {"vehicle.aero.cl_area": 0.0, "vehicle.aero.drag_coefficient": 0.0}
    launch = simulate(SCENES / "fs_accel_75m.yaml", [still, {**still, "vehicle.suspension.anti_squat": 0.5},
                                                     {**still, "vehicle.suspension.anti_squat": 1.0}], fp="f64")
    v = load_scene(SCENES / "fs_accel_75m.yaml").vehicle
    d = [_compression(r, v, ("rl", "rr"), 0.5, 1.5) for r in launch]
    assert d[0].mean() > 2e-3  # the car squats: 2 mm and more at the rear
    assert np.abs(d[2]).max() < 0.05 * d[0].mean()
    assert d[1].mean() == pytest.approx(0.5 * d[0].mean(), rel=0.05)
    # anti-dive is defined at the brake bias: braking within the tyres' grip, the engine's inertia off the
    # rear wheels (it would take part of their braking force), the front tyres give the bias's share
    man = {"initial_speed": 25.0,
           "sectors": [{"steer": "line", "brake": 0.3, "exit": {"kind": "speed_below", "value": 8.0}}]}
    scene = write_scene("brake", manoeuvre=man, trace_hz=200.0)
    still = {**still, "vehicle.powertrain.engine_inertia": 0.0}
    stops = simulate(scene, [still, {**still, "vehicle.suspension.anti_dive": 0.5},
                             {**still, "vehicle.suspension.anti_dive": 1.0}], fp="f64")
    st = stops[2].trace[(stops[2].trace["t"] > 0.3) & (stops[2].trace["t"] < 1.0)].mean()
    front = (st["fx_fl"] + st["fx_fr"]) / (st["fx_fl"] + st["fx_fr"] + st["fx_rl"] + st["fx_rr"])
    assert front == pytest.approx(v.brakes.bias_front, abs=0.015)
    d = [_compression(r, v, ("fl", "fr"), 0.3, 1.0) for r in stops]
    assert d[0].mean() > 2e-3  # it dives
    assert np.abs(d[2]).max() < 0.05 * d[0].mean()
    assert d[1].mean() == pytest.approx(0.5 * d[0].mean(), rel=0.05)


def test_geometry_errors_are_one_line():
    bad = [({F + "roll_centre_height": 0.35}, "not below the CG"),
           ({R + "anti_roll_bar": -1.0}, "anti_roll_bar"),
           ({F + "static_camber_deg": 15.0}, "static_camber_deg"),
           ({"vehicle.tyre.camber_stiffness": -0.1}, "camber_stiffness"),
           ({"vehicle.tyre.relaxation_length": -0.1}, "relaxation_length"),
           ({F + "toe_deg": 8.0}, "toe_deg"),
           ({"vehicle.suspension.anti_squat": 0.5, "vehicle.powertrain.driven_axle": "front"}, "driven rear wheels")]
    for over, expect in bad:
        msg = str(pytest.raises(ConfigError, load_scene, CIRCLE, over).value)
        assert expect in msg and "\n" not in msg, msg
