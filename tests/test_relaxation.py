"""Tyre relaxation length: the lateral slip the force model sees lags the kinematic one by a first-order
lag in distance rolled. Checked against the analytical step response, for stability at any dt, and
through the car: a vanishing length is today's instant tyre, a real one delays the yaw response by
about the time the car takes to roll it and changes no steady state."""

import numpy as np
import pytest
import taichi as ti
import yaml

from probe import store4, vec4
from single_track import single_track_yaw, yaw_response
from ti_vehsim.config.load import load_scene
from ti_vehsim.engine.batch import ensure_init
from ti_vehsim.model import tyre
from ti_vehsim.report import compute_tables
from ti_vehsim.report.stats import load_sweep
from ti_vehsim.simulation import simulate
from ti_vehsim.sweep.runner import run_sweep
from ti_vehsim.sweep.spec import load_sweep_file
from ti_vehsim.sweep.store import StoreWarning
from conftest import SCENES

A = ti.types.ndarray()


@ti.kernel
def _relax_steps(steady: A, ramp: A, u: A, length: ti.f64, dt: ti.f64, n: ti.i32, out: A):
    ti.loop_config(serialize=True)
    for _ in range(1):
        lagged = ti.Vector([0.0, 0.0, 0.0, 0.0])
        for k in range(n):
            start = vec4(steady, 0) + vec4(ramp, 0) * (k * dt)
            lagged, _share = tyre.relax(lagged, start, start + vec4(ramp, 0) * dt, vec4(u, 0), length, dt)
            store4(out, k, lagged)


def response(steady, u, length, dt, n, ramp=0.0):
    """The lagged slip after each of n steps for a kinematic slip ``steady + ramp t``."""
    ensure_init("cpu", "f64")
    out = np.zeros((n, 4))
    row = lambda a: np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), (4,)).reshape(1, 4))  # noqa: E731
    _relax_steps(row(steady), row(ramp), row(u), length, dt, n, out)
    return out


def test_a_step_in_slip_follows_the_first_order_response_at_any_dt():
    """A step to slip s at constant speed V: s (1 - exp(-V t / sigma)), t the time since the step,
    for every wheel's own speed (reversing too), at a fine and at a coarse step."""
    steady = np.array([0.05, -0.05, 0.08, 0.02])
    u = np.array([15.0, 15.0, 8.0, -20.0])
    sigma = 0.25
    for dt in (1e-3, 7e-3):
        n = int(0.1 / dt)
        got = response(steady, u, sigma, dt, n)
        t = dt * np.arange(1, n + 1)[:, None]
        np.testing.assert_allclose(got, steady * (1.0 - np.exp(-np.abs(u) * t / sigma)), rtol=1e-12, atol=1e-15)
    # a step far longer than the time constant: at the steady slip, never beyond it
    got = response(steady, u, 1e-3, 1.0, 3)
    np.testing.assert_allclose(got, np.broadcast_to(steady, (3, 4)), rtol=1e-14)
    assert np.all(np.abs(response(steady, u, sigma, 0.05, 50)) <= np.abs(steady) * (1 + 1e-15))
    # at rest nothing rolls: the slip holds
    np.testing.assert_array_equal(response(steady, np.zeros(4), sigma, 1e-3, 5), 0.0)


def test_a_ramp_in_slip_follows_its_exact_response_at_any_dt():
    """A slip growing at c per second from zero: c (t - tau (1 - exp(-t / tau))), tau = sigma / |V|, at
    fine and coarse steps and down to walking pace (where the series stands in for 1 - exp(-x))."""
    c = np.array([0.5, -0.3, 1.0, 0.2])
    u = np.array([15.0, 2.0, 0.05, -20.0])
    sigma = 0.25
    for dt in (1e-3, 7e-3, 0.02):
        n = int(0.2 / dt)
        got = response(0.0, u, sigma, dt, n, ramp=c)
        t = dt * np.arange(1, n + 1)[:, None]
        tau = sigma / np.abs(u)
        np.testing.assert_allclose(got, c * (t - tau * (1.0 - np.exp(-t / tau))), rtol=1e-9, atol=1e-12)


def test_relaxation_through_the_car_follows_the_single_track_model_with_lag():
    """ISO 7401 step steer at 15 m/s. A 0.1 mm relaxation length drives as the instant tyre: the two
    differ only at second order in dt (the lagged tyre's force is its slip's at the step's start, the
    instant one's at the wheel angle of the middle of the step), a quarter when dt halves. A 0.3 m one
    (20 ms at 15 m/s) delays the start of the yaw response and brings an overshoot, as the linear
    single-track model with lagged slip angles does (and the instant model does not); the steady yaw
    rate is unchanged."""
    key = "vehicle.tyre.relaxation_length"
    base = {"vehicle.aero.cl_area": 0.0, "vehicle.mass.fuel": 0.0, "trace_hz": 1000.0, "dt": 0.001}  # 1 ms samples
    fine = {**base, "dt": 0.0005}
    sets = [base, {**base, key: 1e-4}, {**base, key: 0.3}, fine, {**fine, key: 1e-4}]
    instant, tiny, lagged, instant_fine, tiny_fine = simulate(SCENES / "fs_step_steer.yaml", sets, fp="f64")
    for c in ("yaw_rate", "vy"):
        a, b = instant.trace[c].to_numpy(), tiny.trace[c].to_numpy()
        gap = np.abs(a - b).max()
        assert gap < 1e-2 * np.abs(a).max(), c
        assert np.abs(instant_fine.trace[c].to_numpy() - tiny_fine.trace[c].to_numpy()).max() < gap / 3.0, c
    for c in ("fy_fl", "fy_rr"):  # the same forces once the steering has settled
        a, b = instant.trace[c].to_numpy()[-500:], tiny.trace[c].to_numpy()[-500:]
        assert np.abs(a - b).max() < 1e-3 * np.abs(a).max(), c
    v = load_scene(SCENES / "fs_step_steer.yaml", sets[2]).vehicle
    tr = lagged.trace
    at, over, r_ss = yaw_response(tr["t"].to_numpy(), tr["yaw_rate"].to_numpy())
    at_lin, over_lin, r_lin = yaw_response(*single_track_yaw(v, tr, 0.3))
    at_inst, over_inst, _ = yaw_response(*single_track_yaw(v, tr, 0.0))
    np.testing.assert_allclose(at[:2], at_lin[:2], atol=0.003)  # 10 % and 50 %: the lag's delay
    assert (at_lin[0] - at_inst[0]) > 0.008  # the instant model is clearly earlier: the check can fail
    assert at[2] - at[0] == pytest.approx(at_lin[2] - at_lin[0], rel=0.10)
    assert over > 0.01 and over_inst < 1e-3 and over == pytest.approx(over_lin, abs=0.01)
    assert r_ss == pytest.approx(yaw_response(instant.trace["t"].to_numpy(), instant.trace["yaw_rate"].to_numpy())[2],
                                 rel=2e-3)
    assert r_ss == pytest.approx(r_lin, rel=0.03)


def test_the_lags_cost_on_the_autocross_at_the_dt_the_docs_give_for_it_is_that_of_a_fine_step():
    """MODEL.md and the README tell a team studying the relaxation length on a track to run at 1 ms:
    there the lag's cost (the same car with L = 0.1 m against L = 0, f64) is within 5 % of a 0.0625 ms
    run's, and slower, as a lag must be; at the scene's own 5 ms it is slower too, but not that close
    (why the docs say so; with the secant in the lateral trapezoid it was faster, -0.026 s). At both,
    a longer lag costs more (0.1, 0.2, 0.3 m)."""
    fine_dt, lengths = 0.0000625, (0.0, 0.1, 0.2, 0.3)
    runs = [{"dt": fine_dt, "vehicle.tyre.relaxation_length": length} for length in lengths[:2]]
    runs += [{"dt": dt, "vehicle.tyre.relaxation_length": length} for dt in (0.001, 0.005) for length in lengths]
    rs = simulate(SCENES / "fs_autocross.yaml", runs, traces=False, fp="f64")
    assert all(r.status == "ok" for r in rs)
    t = [r.metrics["event_time"] for r in rs]
    fine = t[1] - t[0]
    advised = [x - t[2] for x in t[3:6]]
    shipped = [x - t[6] for x in t[7:10]]
    assert fine > 0.02  # a lag of 0.1 m costs some hundredths of a second here
    assert advised[0] == pytest.approx(fine, rel=0.05)
    assert 0.0 < shipped[0] < 0.5 * fine  # the documented limitation, so that a fix is noticed
    for cost in (advised, shipped):
        assert cost[0] < cost[1] < cost[2], cost


def _lag_sweep(tmp_path, *extra):
    doc = {"name": "lag", "scenes": [str(SCENES / "fs_autocross.yaml"), str(SCENES / "fs_step_steer.yaml"),
                                     str(SCENES / "fs_accel_75m.yaml")],
           "factors": [{"path": "vehicle.tyre.relaxation_length", "name": "relax", "levels": [0.0, 0.1]}, *extra],
           "metrics": ["event_time"]}
    path = tmp_path / f"lag{len(list(tmp_path.iterdir()))}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_sweep_of_the_relaxation_length_on_a_track_is_warned_where_its_step_is_too_coarse(tmp_path):
    """The lag's cost is what such a sweep asks for, and the scenes' dt does not resolve it on a track
    with corners (above): the sweep says so, naming the factor, the scene and the step, once it
    starts. Not on the step steer (open loop, second order) nor on the straight acceleration run, nor
    once the sweep asks for 1 ms, nor for a lag that does not vary."""
    notes = load_sweep_file(_lag_sweep(tmp_path)).step_notes()
    assert len(notes) == 1 and "'relax'" in notes[0] and "fs_autocross" in notes[0] and "5 ms" in notes[0]
    assert "levels: [0.001]" in notes[0] and "\n" not in notes[0]
    assert load_sweep_file(_lag_sweep(tmp_path, {"path": "dt", "levels": [0.001]})).step_notes() == []
    coarse = load_sweep_file(_lag_sweep(tmp_path, {"path": "dt", "levels": [0.001, 0.002]})).step_notes()
    assert len(coarse) == 1 and "2 ms" in coarse[0]
    one = _lag_sweep(tmp_path)
    doc = yaml.safe_load(one.read_text())
    doc["factors"][0]["levels"] = [0.1]
    one.write_text(yaml.safe_dump(doc))
    assert load_sweep_file(one).step_notes() == []
    with pytest.warns(StoreWarning, match="fs_autocross at dt = 5 ms"):
        run_sweep(_lag_sweep(tmp_path), tmp_path / "out", limit=1)
    manifest = yaml.safe_load((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["step_notes"] == notes
    tables = compute_tables(load_sweep(tmp_path / "out"))
    assert notes[0] in list(tables["notes"]["note"])  # the report says it too
