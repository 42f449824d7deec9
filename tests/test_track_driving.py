"""The full-car model driving tracks: skidpad physics, straight = acceleration scene, mirror symmetry,
the car's speed plan against the independent QSS, a driver that drives its plan, design changes that
cost what the plan says, and every shipped track completed on track."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from envelope import envelope_vehicle
from ti_vehsim.config.load import load_scene
from ti_vehsim.simulation import simulate
from ti_vehsim.track.speedplan import speed_plan
from conftest import SCENES, VEHICLES

TRACK_SCENES = ["fs_skidpad", "fs_autocross", "fs_endurance"]


@pytest.fixture(scope="module")
def shipped():
    return {name: simulate(SCENES / f"{name}.yaml", traces=name != "fs_endurance")[0] for name in TRACK_SCENES}


def test_the_skidpads_lap_table_gives_its_rules_time(shipped):
    """The skidpad (an open track of six sectors): the rules' time is the mean of the timed laps, and
    the one lap of the lap table is the event."""
    from ti_vehsim.model.path import path_arrays

    r = shipped["fs_skidpad"]
    lt = r.laps()
    timed_sectors = path_arrays(load_scene(SCENES / "fs_skidpad.yaml").scene).timed_sectors
    assert len(timed_sectors) == 2
    timed = [lt[f"sector_{k + 1}_time"].iloc[0] for k in timed_sectors]  # the timed right and left laps
    assert len(lt) == 1 and np.mean(timed) == pytest.approx(r.metrics["skidpad_time"], rel=1e-9)
    assert lt["lap_time"].iloc[0] == pytest.approx(r.metrics["event_time"], rel=1e-9)


def test_every_shipped_track_is_completed_on_track(shipped):
    for name, run in shipped.items():
        assert run.status == "ok", (name, run.message)
        assert run.metrics["time_off_track"] == 0.0, name
        assert np.isfinite(run.metrics["event_time"])
    endurance = shipped["fs_endurance"].metrics
    assert endurance["laps"] == 22 and endurance["fuel_used"] > 1.0  # fuel burns off over 20 km


def test_an_open_tracks_lap_and_sectors_add_up_to_its_event_time(shipped):
    """The finish of an open track is a timing line like the others: the lap time is the event time and
    the sectors add up to it (the last split is taken in the step that ends the run)."""
    m = shipped["fs_autocross"].metrics
    sectors = [m[f"sector_{i}_time"] for i in (1, 2, 3)]
    assert np.all(np.isfinite(sectors)) and min(sectors) > 5.0
    assert m["lap_time"] == pytest.approx(m["event_time"], abs=1e-6)
    assert sum(sectors) == pytest.approx(m["event_time"], abs=1e-5)


def test_skidpad_lap_matches_steady_cornering_at_the_tyre_limit(shipped):
    """The timed laps are steady cornering on the lane-centre circle, at the driver's grip margin of the
    independent QSS's cornering limit for that radius (within the few per cent a full car gives away to
    a quasi-steady one)."""
    run = shipped["fs_skidpad"]
    ls = load_scene(SCENES / "fs_skidpad.yaml")
    tr = run.trace
    b = ls.scene.track.geometry().sector_bounds
    lap = tr[(tr["distance"] > b[2] + 5) & (tr["distance"] < b[3] - 5)]  # the second right lap
    ay, speed = lap["ay"].abs().mean(), lap["speed"].mean()
    radius = speed ** 2 / ay  # the radius actually driven
    assert radius == pytest.approx(9.125, rel=0.05)
    assert run.metrics["skidpad_time"] == pytest.approx(2 * math.pi * radius / math.sqrt(ay * radius), rel=0.03)
    ev = envelope_vehicle(ls.vehicle)
    v_limit = float(ev.apex_speed(np.array([1.0 / 9.125]))[0])
    assert speed == pytest.approx(math.sqrt(ls.vehicle.driver.grip_margin) * v_limit, rel=0.04)
    assert speed < v_limit


def _straight_scene(tmp_path):
    doc = {"name": "straight_track", "vehicle": str(VEHICLES / "fs_car.yaml"), "track": str(SCENES / "tracks" / "acceleration.yaml"),
           "manoeuvre": {"initial_speed": 0.0, "sectors": [{"steer": "path", "throttle": 1.0, "exit": {"kind": "laps", "value": 1}}]},
           "limits": {"max_time": 20.0}}
    p = tmp_path / "straight.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_a_straight_track_gives_the_acceleration_time(tmp_path):
    accel = simulate(SCENES / "fs_accel_75m.yaml", traces=False, fp="f64")[0].metrics["event_time"]
    track = simulate(_straight_scene(tmp_path), traces=False, fp="f64")[0].metrics["event_time"]
    assert track == pytest.approx(accel, abs=0.01)


def test_a_mirrored_track_gives_the_same_lap_time(tmp_path):
    spec = yaml.safe_load((SCENES / "tracks" / "autocross.yaml").read_text())
    times = []
    for mirror in (False, True):
        doc = yaml.safe_load((SCENES / "fs_autocross.yaml").read_text())
        doc["vehicle"] = str(VEHICLES / "fs_car.yaml")
        doc["track"] = {**spec, "mirror": mirror}
        p = tmp_path / f"ax_{mirror}.yaml"
        p.write_text(yaml.safe_dump(doc))
        run = simulate(p, traces=True, fp="f64")[0]
        assert run.status == "ok"
        times.append((run.metrics["event_time"], run.metrics["plan_lap_time"], run.trace))
    (t0, p0, tr0), (t1, p1, tr1) = times
    assert p1 == pytest.approx(p0, rel=1e-9)
    assert t1 == pytest.approx(t0, rel=2e-3)
    assert np.sign(tr0["yaw_rate"].iloc[200]) == -np.sign(tr1["yaw_rate"].iloc[200])


@pytest.mark.parametrize("name", TRACK_SCENES)
def test_the_cars_plan_is_the_independent_qss(name, shipped):
    """The kernel's speed plan at full grip against the library's 4-wheel QSS of the same car (numpy,
    written apart from it): lap time within 1 %, every station's speed within 5 %."""
    ls = load_scene(SCENES / f"{name}.yaml")
    g = ls.scene.track.geometry()
    ref = speed_plan(g, envelope_vehicle(ls.vehicle), v_start=None if g.closed else 0.0)
    assert shipped[name].metrics["plan_lap_time"] == pytest.approx(ref.lap_time, rel=0.01)
    full = simulate(SCENES / f"{name}.yaml", {"vehicle.driver.grip_margin": 1.0, "limits.max_time": 1.0},
                    fp="f64")[0].plan[: g.n]
    moving = ref.v > 3.0
    np.testing.assert_allclose(full[moving], ref.v[moving], rtol=0.05)


CAMBER = {"vehicle.tyre.camber_stiffness": 0.8, "vehicle.tyre.camber_grip_loss": 2.0,
          "vehicle.suspension.front.camber_roll": 0.6, "vehicle.suspension.rear.camber_roll": 0.6}


def _static_camber(deg):
    return {**CAMBER, "vehicle.suspension.front.static_camber_deg": deg, "vehicle.suspension.rear.static_camber_deg": deg}


@pytest.mark.parametrize("name", ["fs_skidpad", "fs_autocross"])
def test_the_plan_sees_camber_as_the_independent_qss(name):
    """Camber in the plan: tyres with camber terms, wheels losing 0.6 of the roll, at 0 and -3 deg of
    static camber. The kernel's full-grip plan against the library's QSS given each wheel's
    inclination in the turn (written apart, in tests/envelope.py): lap times within 0.2 %, and the
    lap time -3 deg saves (the number a team acts on) within 5 % of the QSS's."""
    sets = [_static_camber(0.0), _static_camber(-3.0)]
    runs = simulate(SCENES / f"{name}.yaml", [{**s, "vehicle.driver.grip_margin": 1.0, "limits.max_time": 1.0}
                                             for s in sets], fp="f64", traces=False)
    kernel, qss = [], []
    for s, run in zip(sets, runs):
        ls = load_scene(SCENES / f"{name}.yaml", s)
        g = ls.scene.track.geometry()
        qss.append(speed_plan(g, envelope_vehicle(ls.vehicle), v_start=None if g.closed else 0.0).lap_time)
        kernel.append(run.metrics["plan_lap_time"])
    np.testing.assert_allclose(kernel, qss, rtol=2e-3)
    assert qss[1] - qss[0] < -0.1
    assert kernel[1] - kernel[0] == pytest.approx(qss[1] - qss[0], rel=0.05)


def test_static_camber_costs_on_the_skidpad_what_the_plan_says():
    """A static-camber sweep on the skidpad (0 to -3 deg, the wheels losing 0.6 of the roll): the car's
    time falls smoothly with every half degree, and its relative change within 20 % of its own
    full-grip plan's (the driver drives a plan that knows the camber)."""
    levels = np.arange(0.0, -3.01, -0.5)
    runs = simulate(SCENES / "fs_skidpad.yaml", [_static_camber(float(c)) for c in levels], traces=False)
    assert all(r.status == "ok" for r in runs)
    t = np.array([r.metrics["skidpad_time"] for r in runs])
    plan = np.array([r.metrics["plan_lap_time"] for r in runs])
    assert np.all(np.diff(t) < 0) and np.all(np.diff(plan) < 0)
    assert t[-1] / t[0] - 1 == pytest.approx(plan[-1] / plan[0] - 1, rel=0.20)
    assert t[0] - t[-1] > 0.02


def test_the_car_drives_within_4_percent_of_its_full_grip_plan(shipped):
    """A driver that drives the plan: the full car's lap within 4 % of its own quasi-steady limit (the
    plan at full grip) on the autocross and each endurance lap, and its hardest braking within 10 % of
    the plan it follows."""
    ax = shipped["fs_autocross"].metrics
    assert ax["event_time"] < 1.04 * ax["plan_lap_time"]
    en = shipped["fs_endurance"].metrics
    assert en["best_lap_time"] < 1.04 * en["plan_lap_time"] and en["mean_lap_time"] < 1.04 * en["plan_lap_time"]
    run = shipped["fs_autocross"]
    g = load_scene(SCENES / "fs_autocross.yaml").scene.track.geometry()
    v = run.plan[: g.n]
    planned = -((v[1:] ** 2 - v[:-1] ** 2) / (2 * g.ds)).min()
    assert run.metrics["max_braking_decel"] == pytest.approx(planned, rel=0.10)


def test_design_changes_cost_what_the_plan_says():
    """What a team acts on: +20 kg, +0.5 m^2 CL.A and both, on the autocross: the full car's lap-time
    change has the sign of its own full-grip plan's and lies within 20 % of it; and an 11-point sweep
    of driver mass reads as a straight line (physics, not driver noise)."""
    base = SCENES / "fs_autocross.yaml"
    sets = [{}, {"vehicle.mass.driver": 95.0}, {"vehicle.aero.cl_area": 3.5},
            {"vehicle.mass.driver": 95.0, "vehicle.aero.cl_area": 3.5}]
    masses = np.linspace(0.0, 100.0, 11)
    runs = simulate(base, sets + [{"vehicle.mass.driver": float(m)} for m in masses], traces=False)
    assert all(r.status == "ok" for r in runs)
    t = np.array([r.metrics["event_time"] for r in runs])
    plan = np.array([r.metrics["plan_lap_time"] for r in runs])
    for k in (1, 2, 3):
        car, qss = t[k] - t[0], plan[k] - plan[0]
        assert np.sign(car) == np.sign(qss) and abs(qss) > 0.1, sets[k]
        assert car == pytest.approx(qss, rel=0.20), sets[k]
    sweep = t[4:]
    assert np.all(np.diff(sweep) > 0)
    fit = np.polyfit(masses, sweep, 1)
    r2 = 1.0 - np.sum((sweep - np.polyval(fit, masses)) ** 2) / np.sum((sweep - sweep.mean()) ** 2)
    assert r2 >= 0.99


def test_the_drivers_plan_stays_inside_the_envelope(shipped):
    """Where the car corners, the plan it follows never asks for more than the cornering limit of the
    independent QSS."""
    run = shipped["fs_autocross"]
    ls = load_scene(SCENES / "fs_autocross.yaml")
    g = ls.scene.track.geometry()
    plan_v = run.plan[: g.n]
    assert plan_v[0] == 0.0 and plan_v.max() > 20.0
    ev = envelope_vehicle(ls.vehicle)
    ay = plan_v ** 2 * np.abs(g.curvature)
    corner = np.abs(g.curvature) > 0.02
    assert np.all(ay[corner] <= ev.ay_max(plan_v[corner]) * (1 + 1e-3))


def test_scenes_on_different_tracks_share_no_batch(shipped):
    """Skidpad and autocross have the same sector program; run together they must still each drive
    their own track (the batch's path is shared by its vehicles)."""
    from ti_vehsim.simulation import run_loaded

    both = run_loaded([load_scene(SCENES / "fs_skidpad.yaml"), load_scene(SCENES / "fs_autocross.yaml")])
    for run, name in zip(both, ("fs_skidpad", "fs_autocross")):
        assert run.status == "ok"
        assert run.metrics["event_time"] == shipped[name].metrics["event_time"]
