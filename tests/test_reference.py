"""The Taichi kernel against its NumPy twin (ti_vehsim.reference.numpy_model), both in float64.

Each test runs a whole scene (or a shortened copy) through ``simulate(..., fp="f64", traces=True)`` and
through the NumPy model, and compares every trace channel at every recorded sample, the status and
the on-the-fly metrics. Tolerance: |taichi - numpy| <= RTOL * max(max|numpy| over the run, FLOOR) per
channel, RTOL = 1e-9 (in practice the two agree bit for bit: same equations in the same order, and
the same polynomial trigonometry on both sides, model/common.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ti_vehsim.engine.batch import STATUS_NAMES
from ti_vehsim.engine.types import TRACE_CHANNELS
from ti_vehsim.reference.numpy_model import run_scene
from ti_vehsim.simulate import _understeer, simulate

SCENES = Path(__file__).resolve().parents[1] / "scenes"

RTOL = 1e-9
FLOOR = 1e-6  # channels that stay ~0 (y on a straight, roll of a symmetric car) are compared absolutely


def _compare(scene, overrides, rtol=RTOL):
    runs = simulate(scene, overrides, fp="f64", traces=True)
    ref = run_scene(scene, overrides, fp="f64")
    for lane, run in enumerate(runs):
        # status and event time
        code = int(ref.state["status"][lane]) or 7
        assert run.status == STATUS_NAMES[code], (lane, run.status, code)
        assert run.metrics["status_time"] == pytest.approx(float(ref.state["status_time"][lane]), rel=rtol, abs=1e-12)
        # traces, sample by sample
        tr, rt = run.trace, ref.traces[lane]
        assert len(tr) == len(rt["t"]), (lane, len(tr), len(rt["t"]))
        worst = []
        for c in TRACE_CHANNELS:
            a, b = tr[c].to_numpy(dtype=float), rt[c]
            scale = max(float(np.abs(b).max()), FLOOR)
            err = float(np.abs(a - b).max()) / scale
            worst.append((err, c))
        worst.sort(reverse=True)
        assert worst[0][0] <= rtol, (lane, worst[:4])
        # metrics reduced on the fly
        for k, v in run.metrics.items():
            if k in ref.metrics:
                w = float(ref.metrics[k][lane])
                if k in ("min_wheel_load", "min_speed") and w > 1e29:
                    w = float("nan")  # simulate() reports an unset minimum as NaN
                if k == "plan_lap_time" and not math.isfinite(v):
                    continue  # simulate() reports it for track scenes only
                assert v == pytest.approx(w, rel=rtol, abs=1e-12, nan_ok=True), (lane, k)
        ug = _understeer(ref.metrics, lane)
        assert run.metrics["understeer_gradient_deg_per_g"] == pytest.approx(ug, rel=1e-7, abs=1e-9, nan_ok=True)
    return runs, ref


def test_accel_75m_with_driver_variants():
    """Standing start, launch clutch, traction control (exponential / linear / off), gear shifts; three
    vehicles in one batch that finish at different times."""
    runs, _ = _compare(SCENES / "fs_accel_75m.yaml", [
        {}, {"vehicle.driver.traction_control.model": "linear"},
        {"vehicle.driver.traction_control.model": "off", "vehicle.mass.driver": 90.0}])
    assert all(r.status == "ok" for r in runs)


def test_step_steer_short(write_scene):
    """ISO 7401 step steer (shortened): line then fixed steer without counter-steer, speed hold."""
    path = write_scene("step_steer_short", dt=0.001, road={"profile": "flat"}, manoeuvre={
        "initial_speed": 15.0, "sectors": [
            {"steer": "line", "speed": 15.0, "exit": {"kind": "time", "value": 0.5}},
            {"steer": "fixed", "steer_deg": 2.0, "counter_steer": False, "speed": 15.0,
             "exit": {"kind": "time", "value": 1.5}}]}, limits={"max_time": 10.0}, response="step_steer")
    runs, _ = _compare(path, {})
    assert runs[0].status == "ok"


def test_steady_circle_short(write_scene):
    """ISO 4138 constant radius (shortened): path following on a closed circle, speed ramp, the
    understeer regression and path metrics."""
    path = write_scene("circle_short", dt=0.001, road={"profile": "flat"}, manoeuvre={
        "initial_speed": 9.0, "circle": {"radius": 30.0, "direction": "left"}, "sectors": [
            {"steer": "path", "speed": 9.0, "speed_ramp": 1.0, "exit": {"kind": "time", "value": 2.5}}]},
        limits={"max_time": 10.0})
    runs, ref = _compare(path, {})
    assert runs[0].status == "ok"
    assert ref.metrics["us_n"][0] > 50  # the regression window was used


def test_slalom_short_thesis_car(write_scene):
    """A shortened thesis slalom with the thesis tyre fit: speed hold, fixed steer with yaw limits and
    counter-steer, every exit kind of the slalom, braking to a stop under anti-lock."""
    sectors = [
        {"steer": "line", "throttle": 1.0, "exit": {"kind": "x_above", "value": 15.0}},
        {"steer": "line", "speed": 12.0, "exit": {"kind": "x_above", "value": 25.0}},
        {"steer": "fixed", "steer_deg": 15.0, "yaw_limit_deg": 30.0, "throttle": 1.0, "exit": {"kind": "y_above", "value": 1.5}},
        {"steer": "fixed", "steer_deg": -15.0, "yaw_limit_deg": 15.0, "throttle": 1.0, "exit": {"kind": "y_below", "value": -1.5}},
        {"steer": "fixed", "steer_deg": 15.0, "yaw_limit_deg": 30.0, "throttle": 1.0, "exit": {"kind": "y_above", "value": -0.5}},
        {"steer": "line", "brake": 1.0, "exit": {"kind": "speed_below", "value": 1.0}},
    ]
    path = write_scene("slalom_short", vehicle="thesis_car", dt=0.001, road={"profile": "flat"},
                       manoeuvre={"initial_speed": 5.0, "sectors": sectors}, limits={"max_time": 30.0})
    runs, _ = _compare(path, {})
    assert runs[0].status == "ok"


def test_iso8608_road(write_scene):
    """Random ISO 8608 class C roughness (counter-based hash), two seeds in one batch."""
    path = write_scene("rough_accel", dt=0.001, road={"profile": "iso8608", "roughness_class": "C", "seed": 3},
                       manoeuvre={"initial_speed": 5.0, "sectors": [
                           {"steer": "line", "throttle": 1.0, "exit": {"kind": "distance", "value": 25.0}}]},
                       limits={"max_time": 10.0})
    runs, _ = _compare(path, [{}, {"road.seed": 11}])
    z = [r.trace["zr_fl"].to_numpy()[:150] for r in runs]
    assert np.abs(z[0]).max() > 1e-3 and np.abs(z[0] - z[1]).max() > 1e-3  # rough, and seed-dependent


@pytest.mark.parametrize("name,keys", [
    ("rig_step", {"road": {"profile": "step", "input": "time", "height": 0.02, "at": 0.3}, "end": 1.0}),
    ("rig_sine", {"road": {"profile": "sine", "input": "time", "sides": "left", "height": 0.01, "frequency": 2.0,
                           "at": 0.2}, "end": 1.0}),
])
def test_post_rig(write_scene, name, keys):
    """Hold-still rig inputs in time: rounded step under all wheels, sine under the left ones."""
    path = write_scene(name, vehicle="thesis_car", dt=0.001, road=keys["road"], manoeuvre={
        "hold_still": True, "sectors": [{"steer": "line", "brake": 1.0, "exit": {"kind": "time", "value": keys["end"]}}]},
        limits={"max_time": 3.0})
    runs, _ = _compare(path, {})
    assert runs[0].status == "ok"
    assert math.isfinite(runs[0].metrics["max_roll"])


def test_track_speed_plan_skidpad_start():
    """Track driving (first 3 s of the FS skidpad): each vehicle's speed plan computed at reset, pure
    pursuit of the centreline at the planned speed; two plan margins in one batch."""
    runs, ref = _compare(SCENES / "fs_skidpad.yaml", [{"limits.max_time": 3.0},
                                                      {"limits.max_time": 3.0, "manoeuvre.plan_margin": 0.8}])
    assert all(r.status == "timeout" for r in runs)
    for lane, r in enumerate(runs):
        assert r.metrics["plan_lap_time"] == pytest.approx(float(ref.metrics["plan_lap_time"][lane]), rel=RTOL)
