"""A sweep chunk validated once and converted as arrays (``sweep.launch``, ``config.lanes``,
``engine.params.lane_matrices``) gives what loading and converting every run on its own gives:
the same packed parameters and initial state bit for bit, the same message for every bad
override, and the same results table, cell for cell."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from ti_vehsim.config.lanes import LaneSet, leaf
from ti_vehsim.config.load import ConfigError, load_scene
from ti_vehsim.engine import params as P
from ti_vehsim.engine.layout import PARAM_LAYOUT, PARAM_WIDTH, STATE_LAYOUT, STATE_WIDTH, pack_host
from ti_vehsim.sweep.launch import Preparer, one_line

ROOT = Path(__file__).resolve().parents[1]
ACCEL = ROOT / "scenes" / "fs_accel_75m.yaml"
SKIDPAD = ROOT / "scenes" / "fs_skidpad.yaml"

RANGES = {  # numbers every subsystem's conversion reads, some through derived quantities
    "vehicle.mass.driver": (55.0, 100.0), "vehicle.mass.sprung": (140.0, 170.0), "vehicle.mass.fuel": (0.0, 5.0),
    "vehicle.mass.unsprung_rear": (8.0, 12.0), "vehicle.cg.x": (0.7, 0.9), "vehicle.cg.y": (-0.02, 0.02),
    "vehicle.cg.z": (0.25, 0.32), "vehicle.geometry.track_front": (1.15, 1.3),
    "vehicle.suspension.front.spring_rate": (2.0e4, 3.0e4), "vehicle.suspension.rear.damping": (1.0e3, 3.0e3),
    "vehicle.tyre.tcc": (0.9, 1.1), "vehicle.tyre.loaded_radius": (0.2, 0.25),
    "vehicle.powertrain.final_drive": (2.8, 3.8), "vehicle.powertrain.upshift_rpm": (11500.0, 12900.0),
    "vehicle.aero.cl_area": (2.0, 4.0), "vehicle.brakes.bias_front": (0.5, 0.7),
    "vehicle.driver.max_steer_deg": (20.0, 30.0), "dt": (0.0005, 0.002), "limits.max_time": (5.0, 20.0),
    "manoeuvre.initial_speed": (0.0, 5.0), "trace_hz": (50.0, 200.0), "road.height": (0.0, 0.01),
}


def _old(scene: Path, sets: list[dict]) -> tuple[np.ndarray, np.ndarray, int]:
    loaded = [load_scene(scene, ov) for ov in sets]
    prow, srow, steps = P.batch_rows(loaded, lambda lane: -1)
    return pack_host(prow, PARAM_LAYOUT, PARAM_WIDTH), pack_host(srow, STATE_LAYOUT, STATE_WIDTH), steps


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


@pytest.mark.parametrize("scene", [ACCEL, SKIDPAD], ids=["accel", "skidpad"])
def test_the_arrays_are_those_of_each_run_converted_alone(scene):
    rng = np.random.default_rng(7)
    sets = [{p: float(rng.uniform(lo, hi)) for p, (lo, hi) in RANGES.items()} for _ in range(37)]
    for k, ov in enumerate(sets):
        ov["road.seed"] = k  # an integer leaf
    prep = Preparer([scene]).prepare([(k, 0, ov) for k, ov in enumerate(sets)])
    assert not prep.invalid and not prep.loaded and len(prep.launches) == 1  # every run took the arrays
    la = prep.launches[0]
    params, state, steps = _old(scene, [sets[k] for k in la.lanes])
    assert _bits(la.params) == _bits(params)
    assert _bits(la.state) == _bits(state)
    assert la.max_steps == steps


def test_a_conversion_written_for_numbers_is_converted_lane_by_lane():
    t = load_scene(ACCEL)
    lanes = LaneSet.of(t, [leaf(t, "vehicle.mass.driver")], [[60.0, 75.0, 90.0, 72.0, 71.0]])
    entries = [e for e in PARAM_LAYOUT if e[0] == "chassis" and e[1] in ("dry_mass", "corner_x")]

    def branchy(vehicle, scene):  # `if` on a value: an array cannot answer it
        heavy = vehicle.mass.driver > 72.5
        return {"dry_mass": 2.0 if heavy else 1.0, "corner_x": [vehicle.mass.driver, 0.0, 0.0, 1.0]}

    out = np.zeros((5, PARAM_WIDTH))
    P._group_rows(out, lanes, branchy, entries)
    assert out[:, entries[0][2]].tolist() == [1.0, 2.0, 2.0, 1.0, 1.0]
    assert out[:, entries[1][2]].tolist() == [60.0, 75.0, 90.0, 72.0, 71.0]


GOOD = {"vehicle.mass.driver": 75.0, "vehicle.cg.x": 0.8, "dt": 0.001, "limits.max_time": 10.0,
        "vehicle.powertrain.upshift_rpm": 12000.0, "road.seed": 3, "manoeuvre.initial_speed": 1.0,
        "limits.max_speed": 100.0}
BAD = [  # each differs from GOOD in one or two values; bounds, types and every kind of validator
    {"vehicle.mass.driver": -1.0}, {"vehicle.mass.driver": math.nan}, {"vehicle.mass.driver": math.inf},
    {"vehicle.mass.driver": True}, {"vehicle.mass.driver": "heavy"}, {"vehicle.mass.driver": 10 ** 400},
    {"vehicle.mass.sprung": 0.0}, {"vehicle.tyre.tcc": -0.5}, {"vehicle.powertrain.efficiency": 1.5},
    {"vehicle.cg.x": 5.0}, {"vehicle.cg.y": 2.0}, {"vehicle.powertrain.upshift_rpm": 20000.0},
    {"vehicle.powertrain.downshift_target_rpm": 12100.0}, {"vehicle.aero.cl_area": -1.0},
    {"dt": 0.5}, {"dt": 0.0}, {"dt": 1e-5, "limits.max_time": 7000.0}, {"limits.max_time": -3.0},
    {"manoeuvre.initial_speed": 200.0}, {"limits.max_speed": 3.0, "manoeuvre.initial_speed": 10.0},
    {"road.seed": -1}, {"road.seed": 1.5}, {"road.seed": 2 ** 31}, {"trace_hz": 0.0},
    {"vehicle.mass.nope": 1.0}, {"vehicle.suspension.front.spring_rate": 0.0},
]


@pytest.mark.parametrize("bad", BAD, ids=[",".join(f"{k}={v!r}" for k, v in b.items())[:60] for b in BAD])
def test_a_bad_override_gets_the_message_of_its_full_validation(bad):
    ov = {**GOOD, **bad}
    with pytest.raises(ConfigError) as exc:
        load_scene(ACCEL, ov)
    prep = Preparer([ACCEL]).prepare([(0, 0, ov), (1, 0, dict(GOOD)), (2, 0, {**GOOD, "vehicle.mass.driver": 80.0})])
    assert prep.invalid == {0: one_line(exc.value)}
    assert not prep.loaded and [la.lanes for la in prep.launches] == [[1, 2]]  # the good ones took the arrays


def _prepared_and_alone(sets: list[dict]):
    """The runs prepared as a chunk, and the error each run's own full validation gives (by position)."""
    prep = Preparer([ACCEL]).prepare([(k, 0, ov) for k, ov in enumerate(sets)])
    expected = {}
    for k, ov in enumerate(sets):
        try:
            load_scene(ACCEL, ov)
        except ConfigError as exc:
            expected[k] = one_line(exc)
    return prep, expected


def test_random_overrides_in_and_out_of_bounds_are_judged_as_by_full_validation():
    rng = np.random.default_rng(11)
    rc = ["vehicle.suspension.front.roll_centre_height", "vehicle.suspension.rear.roll_centre_height"]
    paths = sorted(RANGES) + ["vehicle.powertrain.downshift_target_rpm", "limits.max_speed", "vehicle.cg.y"] + rc
    wide = {**RANGES, "vehicle.powertrain.downshift_target_rpm": (10000.0, 13000.0), "limits.max_speed": (1.0, 20.0),
            "vehicle.cg.y": (-0.7, 0.7), "vehicle.cg.x": (0.2, 2.0), "dt": (0.0, 0.03),
            **{p: (0.0, 0.4) for p in rc}}
    sets = []
    for _ in range(300):
        ov = {}
        for p in rng.choice(paths, size=3, replace=False):
            lo, hi = wide[p]
            v = float(rng.uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo)))
            ov[p] = round(v) if rng.random() < 0.2 else v  # an int where a float is expected
        sets.append(ov)
    prep, expected = _prepared_and_alone(sets)
    assert prep.invalid == expected
    assert 50 < len(expected) < 250 and not prep.loaded
    for la in prep.launches:
        params, state, steps = _old(ACCEL, [sets[k] for k in la.lanes])
        assert _bits(la.params) == _bits(params) and _bits(la.state) == _bits(state) and la.max_steps == steps


def test_the_vehicles_checks_across_fields_judge_every_lane_at_once_as_full_validation_does():
    """``VehicleSpec``'s CG and roll-centre checks run once over the chunk's arrays
    (``schema.cross_checks``): on and either side of each boundary (cg.x at the wheelbase, |cg.y| at
    half the narrower track, a roll centre at the CG height) each lane is refused exactly when its
    own validation refuses it, with that validation's message."""
    L, half = 1.53, 0.5 * min(1.22, 1.20)
    near = [-1e-9, 0.0, 1e-9]
    sets = [{"vehicle.cg.x": L + d} for d in near]
    sets += [{"vehicle.cg.y": sign * (half + d)} for d in near for sign in (1.0, -1.0)]
    sets += [{"vehicle.geometry.track_rear": 2.0 * (0.02 + d), "vehicle.cg.y": 0.02} for d in near]
    sets += [{f"vehicle.suspension.{axle}.roll_centre_height": 0.29 + d} for d in near for axle in ("front", "rear")]
    sets += [{"vehicle.suspension.rear.roll_centre_height": 0.1, "vehicle.cg.z": 0.1 + d} for d in near]
    sets += [{"vehicle.cg.x": L + 0.1, "vehicle.suspension.front.roll_centre_height": 0.5}, {"vehicle.cg.x": 0.8}]
    prep, expected = _prepared_and_alone(sets)
    assert prep.invalid == expected
    # refused at and beyond each boundary (strict inequalities); the last bad lane fails two checks and
    # is named by the first
    assert sorted(expected) == [1, 2, 5, 6, 7, 8, 9, 10, 14, 15, 16, 17, 18, 19, 21]
    assert "cg.x = 1.6300000000000001 m" in expected[21] and not prep.loaded
    assert sorted(list(expected) + [k for la in prep.launches for k in la.lanes]) == list(range(len(sets)))


def test_a_group_of_runs_with_other_files_or_names_gets_its_own_template(tmp_path):
    other = tmp_path / "heavy.yaml"
    doc = yaml.safe_load((ROOT / "scenes" / "vehicles" / "fs_car.yaml").read_text())
    doc["mass"]["sprung"] += 20.0
    other.write_text(yaml.safe_dump(doc))
    sets = [{"vehicle": str(other), "vehicle.mass.driver": 70.0}, {"vehicle.mass.driver": 71.0},
            {"vehicle": str(other), "vehicle.mass.driver": 72.0}, {"vehicle.powertrain.gear_ratios[0]": 6.0}]
    prep = Preparer([ACCEL]).prepare([(k, 0, ov) for k, ov in enumerate(sets)])
    assert not prep.invalid and not prep.loaded
    assert sorted(k for la in prep.launches for k in la.lanes) == [0, 1, 2, 3]
    for la in prep.launches:
        params, state, _ = _old(ACCEL, [sets[k] for k in la.lanes])
        assert _bits(la.params) == _bits(params) and _bits(la.state) == _bits(state)


def _sweep(tmp_path: Path, name: str) -> Path:
    doc = {
        "name": name,
        "scenes": [str(ACCEL)],
        "factors": [
            {"path": "vehicle.mass.driver", "range": [55.0, 100.0]},
            {"path": "vehicle.cg.x", "range": [0.6, 1.8]},  # past the wheelbase: invalid runs
            {"path": "vehicle.powertrain.final_drive", "range": [2.8, 3.8]},
            {"path": "vehicle.aero.cl_area", "range": [2.0, 4.0]},
            {"path": "dt", "range": [0.001, 0.002]},
            {"path": "limits.max_time", "range": [3.0, 8.0]},  # some time out
        ],
        "derived": [{"path": "vehicle.mass.fuel", "expr": "driver / 40"}],
        "constraints": [{"expr": "driver < 97", "message": "too heavy"}],
        "design": {"method": "monte_carlo", "n": 60, "seed": 3},
        "replicates": {"n": 2, "random_road": True},
        "metrics": ["event_time", "top_speed", "sim_time", "status_time"],
        "chunk": 64,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_a_sweep_stores_the_cells_of_runs_validated_and_converted_one_by_one(tmp_path, monkeypatch):
    from ti_vehsim.sweep.runner import run_sweep

    sweep = _sweep(tmp_path, "lanes")
    new = run_sweep(sweep, tmp_path / "new")
    monkeypatch.setattr(Preparer, "_template", lambda self, key, other: None)  # every run on its own
    old = run_sweep(sweep, tmp_path / "old")
    counts = new["status"].value_counts()
    assert counts.get("ok", 0) > 20 and counts.get("invalid", 0) > 10 and counts.get("timeout", 0) > 5
    msgs = new["message"]
    assert msgs.str.contains("puts the CG outside the wheelbase").any() and msgs.str.startswith("too heavy").any()
    pd.testing.assert_frame_equal(new, old, check_exact=True)
    for c in new.columns:
        if new[c].dtype == np.float64:
            assert _bits(new[c].to_numpy()) == _bits(old[c].to_numpy()), c


def test_a_five_million_run_design_is_expanded_a_chunk_at_a_time(tmp_path):
    import tracemalloc

    from ti_vehsim.sweep.plan import Plan
    from ti_vehsim.sweep.runner import _chunks
    from ti_vehsim.sweep.spec import MAX_RUNS, load_sweep_file

    path = tmp_path / "huge.yaml"
    path.write_text(yaml.safe_dump({
        "name": "huge", "scenes": [str(ACCEL)],
        "factors": [{"path": "vehicle.mass.driver", "distribution": {"uniform": {"lo": 65.0, "hi": 85.0}}},
                    {"path": "vehicle.cg.z", "distribution": {"uniform": {"lo": 0.28, "hi": 0.30}}}],
        "design": {"method": "monte_carlo", "n": MAX_RUNS, "seed": 1}}))
    sweep = load_sweep_file(path)
    tracemalloc.start()
    try:
        plan = Plan(sweep)
        chunks = _chunks(sweep, plan, np.zeros(plan.n_runs, dtype=bool), {"fs_accel_75m": {"chunk": 4096}}, 0)
        first = [next(chunks) for _ in range(3)]
        prep = Preparer(sweep.scene_files).prepare(
            [(k, 0, first[2].runs.overrides[first[2].k(rid)]) for k, rid in enumerate(first[2].ids)])
        last = plan.runs(plan.n_runs - 3, plan.n_runs)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert plan.n_runs == MAX_RUNS and first[2].ids == list(range(8192, 12288)) and last.point[-1] == MAX_RUNS - 1
    assert prep.launches[0].params.shape[0] == 4096
    assert peak < 80 * 2 ** 20  # the whole plan would take gigabytes


def test_a_sweep_that_does_not_ask_for_the_plan_lap_time_skips_the_full_grip_plan():
    """The full-grip plan gives only the plan_lap_time metric: without it every other metric is the same
    bit for bit, and the kernel left that plan out (its lap time is NaN)."""
    from ti_vehsim.engine.layout import column
    from ti_vehsim.simulation import run_packed
    from ti_vehsim.sweep.worker import run_chunk

    sets = [{"vehicle.mass.driver": m} for m in (60.0, 75.0, 90.0)]
    prep = Preparer([SKIDPAD]).prepare([(k, 0, ov) for k, ov in enumerate(sets)])
    assert len(prep.launches) == 1 and prep.launches[0].scene.vehicle.driver.grip_margin < 1.0
    asked = ["skidpad_time", "event_time", "max_lateral_accel"]
    without = run_chunk(0, prep, asked)["metrics"]
    with_plan = run_chunk(0, prep, asked + ["plan_lap_time"])["metrics"]
    assert _bits(without) == _bits(with_plan[:, :3])
    assert np.all(np.isfinite(with_plan[:, 3])) and np.all(np.isfinite(without))
    la = prep.launches[0]
    params = la.params.copy()
    params[:, column(PARAM_LAYOUT, "plan", "full_grip")] = 0.0
    _, _, values = run_packed(la.scene, params, la.state, la.max_steps)
    assert np.all(np.isnan(values["plan_lap_time"]))
    assert _bits(values["skidpad_time"]) == _bits(without[:, 0])
