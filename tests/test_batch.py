"""Batch invariants: a vehicle's result does not depend on the batch size, its position in the batch
or the other vehicles in it; diverging vehicles are flagged without touching the others."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ti_vehsim.config.load import ConfigError
from ti_vehsim.simulation import run_loaded, simulate
from ti_vehsim.sweep.resources import load_checked
from conftest import ROOT, SCENES

SCENE = SCENES / "fs_step_steer.yaml"
KEYS = ("event_time", "top_speed", "max_lateral_accel", "min_wheel_load", "max_roll", "yaw_rate_gain")


def _random_sets(n, seed=0):
    rng = np.random.default_rng(seed)
    return [{"vehicle.mass.driver": float(rng.uniform(50, 100)),
             "vehicle.cg.z": float(rng.uniform(0.25, 0.35)),
             "vehicle.suspension.front.spring_rate": float(rng.uniform(20e3, 40e3)),
             "vehicle.tyre.tcc": float(rng.uniform(0.8, 1.1))} for _ in range(n)]


def test_alone_equals_inside_a_batch_of_1000_and_order_does_not_matter():
    sets = _random_sets(1000)
    target = sets[417]
    alone = simulate(SCENE, [target], traces=False)[0]
    batch = simulate(SCENE, sets, traces=False)
    assert [r.status for r in batch].count("ok") == 1000
    for k in KEYS:
        assert batch[417].metrics[k] == alone.metrics[k], k  # bit for bit
    perm = np.random.default_rng(1).permutation(1000)
    shuffled = simulate(SCENE, [sets[i] for i in perm], traces=False)
    for j, i in enumerate(perm[:50]):
        for k in KEYS:
            assert shuffled[j].metrics[k] == batch[i].metrics[k]


def _metrics_equal(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(a[k] == b[k] or (np.isnan(a[k]) and np.isnan(b[k])) for k in a)


@pytest.mark.parametrize("scene, vehicle", [("fs_autocross.yaml", None), ("fs_accel_75m.yaml", "vehicles/fs_ev.yaml")])
def test_untraced_runs_made_ready_as_lanes_equal_each_run_loaded_on_its_own(scene, vehicle):
    """Untraced, ``simulate`` validates the scene once per group of runs and applies their numbers as
    arrays over the lanes, as a sweep does. Every field of every result (status, message, each metric
    in its order, split times, the viewer's geometry, the scene's name) is the one that loading each
    run on its own gives, and an invalid run raises the error its own loading raises."""
    sets = [{}, {"vehicle.mass.driver": 95.0, "vehicle.cg.z": 0.31}, {"name": "renamed", "vehicle.aero.cl_area": 2.0},
            {"dt": 0.002}, {"limits.max_time": 2.0}, {"vehicle.suspension.front.anti_roll_bar": 20000.0}]
    fast = simulate(SCENES / scene, sets, vehicle=vehicle, traces=False)
    own = run_loaded(load_checked(SCENES / scene, sets, False, vehicle=vehicle), sets, trace_runs=False)
    assert [r.status for r in own] == ["ok"] * 4 + ["timeout", "ok"]
    for a, b in zip(fast, own):
        assert (a.status, a.message, a.overrides, a.scene, a.sectors_per_lap, a.closed) == \
            (b.status, b.message, b.overrides, b.scene, b.sectors_per_lap, b.closed)
        assert _metrics_equal(a.metrics, b.metrics)
        assert a.geometry == b.geometry and [type(v) for v in a.geometry.values()] == \
            [type(v) for v in b.geometry.values()]
        assert (a.splits is None and b.splits is None) or np.array_equal(a.splits, b.splits)
    assert fast[2].scene == "renamed" and fast[1].geometry["cg_height"] == 0.31
    for bad in ([{}, {"vehicle.mass.driver": -5.0}, {"vehicle.nope": 1}], [{}, {"vehicle.nope": 1}],
                [{}, {"vehicle.cg.z": float("nan")}], [{"dt": "x"}]):
        errors = []
        for run in (lambda: simulate(SCENES / scene, bad, vehicle=vehicle, traces=False),
                    lambda: load_checked(SCENES / scene, bad, False, vehicle=vehicle)):
            with pytest.raises(ConfigError) as exc:
                run()
            errors.append(str(exc.value))
        assert errors[0] == errors[1]


def test_diverging_vehicles_do_not_touch_the_others():
    good = _random_sets(6, seed=3)
    # absurd parameters: a yaw inertia a thousand times too small makes the explicit yaw mode blow up
    bad = [{"vehicle.inertia.yaw": 0.01}, {"vehicle.inertia.yaw": 0.05, "dt": 0.02}]
    clean = simulate(SCENE, good, traces=False)
    mixed = simulate(SCENE, good[:3] + bad + good[3:], traces=False)
    for r in mixed[3:5]:
        assert r.status == "diverged", (r.status, r.message)
        assert "t = " in r.message and np.isfinite(r.metrics["status_time"])
    for a, b in zip(clean, mixed[:3] + mixed[5:]):
        assert a.status == b.status == "ok"
        for k in KEYS:
            assert a.metrics[k] == b.metrics[k]


def test_f32_agrees_with_f64():
    def run(fp):
        out = subprocess.run([sys.executable, "-m", "ti_vehsim", "simulate", str(SCENES / "fs_accel_75m.yaml"),
                              "--json", "--fp", fp, "--set", "vehicle.mass.driver=60,90"],
                             capture_output=True, text=True, cwd=ROOT, check=True)
        return json.loads(out.stdout)["runs"]
    r32, r64 = run("f32"), run("f64")
    for a, b in zip(r32, r64):
        assert a["status"] == b["status"] == "ok"
        assert a["metrics"]["event_time"] == pytest.approx(b["metrics"]["event_time"], rel=5e-4)  # f32 accumulates ~1e-7 per step over ~4500 steps
        assert a["metrics"]["top_speed"] == pytest.approx(b["metrics"]["top_speed"], rel=5e-4)  # f32 accumulates ~1e-7 per step over ~4500 steps


def test_f32_keeps_time_and_distance_exact_over_the_endurance():
    """The longest shipped scene (22 laps, 1.3 million steps): time is a step count and positions,
    heading, distance and fuel are compensated sums, so float32 lands on float64's event times."""
    runs = {fp: simulate(SCENES / "fs_endurance.yaml", traces=False, fp=fp)[0] for fp in ("f64", "f32")}
    a, b = runs["f64"].metrics, runs["f32"].metrics
    assert runs["f64"].status == runs["f32"].status == "ok"
    assert b["laps"] == a["laps"] == 22
    for k in ("event_time", "best_lap_time", "mean_lap_time", "lap_time"):
        assert b[k] == pytest.approx(a[k], rel=1e-4), k
    # the first sector starts from rest under traction control, which amplifies rounding: 2 ms
    assert b["sector_1_time"] == pytest.approx(a["sector_1_time"], rel=3e-4)
    assert b["distance"] == pytest.approx(a["distance"], rel=1e-5)
    assert b["fuel_used"] == pytest.approx(a["fuel_used"], rel=2e-3)
