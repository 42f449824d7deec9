"""Sweep YAML, designs, expansion, expressions and resources, without running a kernel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ti_vehsim.engine.layout import N_CHANNELS
import yaml

from ti_vehsim.config.load import ConfigError
from ti_vehsim.sweep import expand_sweep, load_sweep_file
from ti_vehsim.sweep.design import design_points, unit_samples
from ti_vehsim.sweep.expr import Expr, ExprError
from ti_vehsim.sweep.plan import replicate_seed
from ti_vehsim.sweep.resources import DoesNotFit, fit_chunk, launch_bytes, parse_bytes, trace_samples
from ti_vehsim.sweep.spec import SweepError

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
THESIS = str(SCENES / "thesis_accel_100m.yaml")
FS_ACCEL = str(SCENES / "fs_accel_75m.yaml")
FS_CIRCLE = str(SCENES / "fs_steady_circle.yaml")


@pytest.fixture
def sweep_file(tmp_path):
    """sweep_file(doc or text) -> path of a sweep YAML in tmp_path (scenes given absolute)."""
    counter = [0]

    def _write(doc, name=None) -> Path:
        counter[0] += 1
        path = tmp_path / (name or f"sweep{counter[0]}.yaml")
        path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False))
        return path

    return _write


def doc(factors, design, scenes=(THESIS,), **extra):
    d = {"name": "t", "scenes": list(scenes), "factors": factors, "design": design}
    d.update(extra)
    return d


RANGE3 = [{"path": "vehicle.mass.driver", "range": [0.0, 120.0]},
          {"path": "vehicle.cg.z", "range": [0.15, 0.3]},
          {"path": "vehicle.powertrain.final_drive", "range": [2.5, 3.5]}]


# --------------------------------------------------------------------------------------------
# designs
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method,n", [("lhs", 50), ("sobol", 64), ("halton", 37), ("monte_carlo", 40)])
def test_sampling_designs_shape_bounds_and_seed(sweep_file, method, n):
    f = sweep_file(doc(RANGE3, {"method": method, "n": n, "seed": 11}))
    sw = load_sweep_file(f)
    pts = pd.DataFrame(design_points(sw))
    assert pts.shape == (n, 3)
    for spec in RANGE3:
        lo, hi = spec["range"]
        assert pts[spec["path"]].between(lo, hi).all()
        assert pts[spec["path"]].std() > 0.2 * (hi - lo)  # spread over the range
    again = pd.DataFrame(design_points(load_sweep_file(f)))
    pd.testing.assert_frame_equal(pts, again)  # reproducible from YAML + seed
    other = pd.DataFrame(design_points(load_sweep_file(sweep_file(doc(RANGE3, {"method": method, "n": n, "seed": 12})))))
    assert not np.allclose(pts.to_numpy(), other.to_numpy())


def test_lhs_one_point_per_stratum():
    for d, n in ((3, 50), (5, 17)):
        U = unit_samples("lhs", n, d, seed=3)
        for j in range(d):
            strata = np.floor(U[:, j] * n).astype(int)
            assert sorted(strata) == list(range(n))


def test_sobol_is_scipy_sobol_and_balanced():
    from scipy.stats import qmc

    U = unit_samples("sobol", 64, 2, seed=5)
    ref = qmc.Sobol(2, scramble=True, rng=np.random.default_rng(5)).random_base2(6)
    np.testing.assert_array_equal(U, ref)
    # a (0, m, 2)-net: every 8 x 8 cell holds exactly one point
    cells = np.floor(U * 8).astype(int)
    assert len({tuple(c) for c in cells}) == 64


def test_full_factorial_count_and_order(sweep_file):
    facs = [{"path": "vehicle.mass.driver", "range": [0, 120], "step": 10},
            {"path": "vehicle.powertrain.final_drive", "levels": [2.8, 3.0, 3.2]}]
    sw = load_sweep_file(sweep_file(doc(facs, {"method": "full_factorial"})))
    pts = design_points(sw)
    assert len(pts) == 13 * 3
    assert [p["vehicle.mass.driver"] for p in pts[:4]] == [0.0, 0.0, 0.0, 10.0]
    assert [p["vehicle.powertrain.final_drive"] for p in pts[:4]] == [2.8, 3.0, 3.2, 2.8]
    assert pts[-1] == {"vehicle.mass.driver": 120.0, "vehicle.powertrain.final_drive": 3.2}


def test_one_at_a_time_around_the_base(sweep_file):
    facs = [{"path": "vehicle.mass.driver", "levels": [50.0, 70.0, 90.0]},
            {"path": "vehicle.cg.z", "range": [0.1, 0.3]}]
    sw = load_sweep_file(sweep_file(doc(facs, {"method": "one_at_a_time", "n_levels": 3})))
    pts = design_points(sw)
    base = {"vehicle.mass.driver": 70.0, "vehicle.cg.z": 0.2}  # the thesis car's values
    assert pts[0] == base
    # driver: 50, 90 (70 is the base); cg.z: 0.1, 0.3 (0.2 is the base)
    assert len(pts) == 1 + 2 + 2
    for p in pts[1:]:
        assert sum(p[k] != base[k] for k in base) == 1


def test_saltelli_is_salib_order(sweep_file):
    from SALib.sample import sobol as salib_sobol

    f = sweep_file(doc(RANGE3, {"method": "saltelli", "n": 64, "seed": 4}))  # N = 8, 2d + 2 = 8
    sw = load_sweep_file(f)
    X = pd.DataFrame(design_points(sw)).to_numpy()
    problem = {"num_vars": 3, "names": ["a", "b", "c"], "bounds": [s["range"] for s in RANGE3]}
    ref = salib_sobol.sample(problem, 8, calc_second_order=True, seed=np.random.default_rng(4))
    np.testing.assert_allclose(X, ref, rtol=1e-12)
    # the report detects the block structure (A, AB_j, BA_j, B)
    from ti_vehsim.report.stats import _second_order

    assert _second_order({}, X, 64, 3) is True
    sw2 = load_sweep_file(sweep_file(doc(RANGE3, {"method": "saltelli", "n": 40, "calc_second_order": False})))
    assert len(design_points(sw2)) == 40  # N = 8, d + 2 = 5


@pytest.mark.parametrize("design,expect", [
    ({"method": "sobol", "n": 100}, "sobol needs n a power of 2; n = 100 is not (use 64 or 128)"),
    ({"method": "saltelli", "n": 100}, "makes N x 8 points with N a power of 2; n = 100 is not one of them "
                                       "(use n = 64 (N = 8) or n = 128 (N = 16))"),
    ({"method": "lhs"}, "lhs needs n"),
    ({"method": "full_factorial"}, "full_factorial needs levels"),
    ({"method": "lhs", "n": 8, "calc_second_order": True}, "calc_second_order is for method: saltelli"),
])
def test_designs_that_cannot_be_built(sweep_file, design, expect):
    f = sweep_file(doc(RANGE3, design))
    with pytest.raises(ConfigError) as e:
        load_sweep_file(f)
    msg = str(e.value).replace(" for its balance properties", "")
    assert expect in msg
    assert str(f.name) in msg and ":" in msg


def test_factorial_n_must_match(sweep_file):
    facs = [{"path": "vehicle.mass.driver", "levels": [50.0, 70.0]}]
    with pytest.raises(SweepError, match=r"makes 2 points, not n = 10"):
        load_sweep_file(sweep_file(doc(facs, {"method": "full_factorial", "n": 10})))


# --------------------------------------------------------------------------------------------
# distributions
# --------------------------------------------------------------------------------------------
def test_distributions_map_through_ppf(sweep_file):
    from scipy import stats

    facs = [
        {"path": "vehicle.mass.sprung", "distribution": {"normal": {"sd": 2.0}}},  # mean: nominal 165
        {"path": "vehicle.cg.z", "distribution": {"truncnorm": {"sd": 0.02, "lo": 0.18, "hi": 0.21}}},
        {"path": "vehicle.tyre.tcc", "distribution": {"triangular": {"lo": 0.6, "hi": 0.75}}},
        {"path": "vehicle.powertrain.final_drive", "distribution": {"uniform": {"lo": 2.9, "hi": 3.1}}},
        {"path": "vehicle.powertrain.shift_time", "distribution": {"choice": {"values": [0.0, 0.05], "p": [0.25, 0.75]}}},
    ]
    sw = load_sweep_file(sweep_file(doc(facs, {"method": "monte_carlo", "n": 4000, "seed": 1})))
    pts = pd.DataFrame(design_points(sw))
    U = np.random.default_rng(1).random((4000, 5))
    np.testing.assert_allclose(pts["vehicle.mass.sprung"], stats.norm(165.0, 2.0).ppf(U[:, 0]), rtol=1e-12)
    assert abs(pts["vehicle.mass.sprung"].mean() - 165.0) < 0.2
    assert pts["vehicle.cg.z"].between(0.18, 0.21).all()
    tri = pts["vehicle.tyre.tcc"]
    assert tri.between(0.6, 0.75).all() and abs(tri.mean() - (0.6 + 0.7 + 0.75) / 3) < 0.005  # mode = nominal 0.7
    assert pts["vehicle.powertrain.final_drive"].between(2.9, 3.1).all()
    share = (pts["vehicle.powertrain.shift_time"] == 0.05).mean()
    assert abs(share - 0.75) < 0.03
    info = {f.path: f.info() for f in sw.factors}
    assert info["vehicle.mass.sprung"]["kind"] == "continuous"
    assert info["vehicle.mass.sprung"]["distribution"]["normal"]["mean"] == 165.0
    assert info["vehicle.powertrain.shift_time"] == {
        "path": "vehicle.powertrain.shift_time", "kind": "discrete", "levels": [0.0, 0.05],
        "distribution": {"choice": {"values": [0.0, 0.05], "p": [0.25, 0.75]}}}
    assert info["vehicle.cg.z"]["bounds"] == [0.18, 0.21]


# --------------------------------------------------------------------------------------------
# expansion: runs, seeds, derived parameters, constraints
# --------------------------------------------------------------------------------------------
def test_expansion_ids_seeds_and_common_random_numbers(sweep_file):
    facs = [{"path": "vehicle.cg.z", "range": [0.25, 0.33]}]
    d = doc(facs, {"method": "lhs", "n": 5, "seed": 99}, scenes=(FS_ACCEL, FS_CIRCLE),
            replicates={"n": 3, "random_road": True})
    plan = expand_sweep(sweep_file(d))
    t = plan.table
    assert len(t) == 5 * 3 * 2 and list(t["run_id"]) == list(range(30))
    assert list(t.columns[:5]) == ["run_id", "point", "replicate", "scene", "seed"]
    # run_id = (point x replicates + replicate) x scenes + scene
    assert (t["run_id"] == (t["point"] * 3 + t["replicate"]) * 2 + t["scene"].map({"fs_accel_75m": 0, "fs_steady_circle": 1})).all()
    # common random numbers: one seed per replicate, shared by every point and scene
    assert t.groupby("replicate")["seed"].nunique().eq(1).all()
    assert t.groupby("seed")["replicate"].nunique().eq(1).all()
    assert t["seed"].nunique() == 3
    assert [replicate_seed(99, r) for r in range(3)] == sorted(set(t["seed"]), key=list(t["seed"]).index)
    for i in range(len(t)):
        ov = plan.overrides[i]
        assert ov["road.seed"] == t["seed"][i]
        assert ov["road.profile"] == "iso8608" and ov["road.roughness_class"] == "C"
        assert ov["vehicle.cg.z"] == t["vehicle.cg.z"][i]
    # the same factor values on every scene and replicate of a point
    assert t.groupby("point")["vehicle.cg.z"].nunique().eq(1).all()
    # --limit: the first N runs
    lim = expand_sweep(sweep_file(d), limit=7)
    pd.testing.assert_frame_equal(lim.table, t.iloc[:7])
    assert lim.n_design_runs == 30 and lim.n_runs == 7
    assert expand_sweep(sweep_file(d)).hash == plan.hash


def test_derived_ballast_keeps_total_mass_and_constraints(sweep_file):
    facs = [{"path": "vehicle.mass.driver", "name": "driver", "levels": [50.0, 70.0, 90.0, 110.0]}]
    d = doc(facs, {"method": "full_factorial"},
            derived=[{"path": "vehicle.mass.sprung", "expr": "165 + 70 - driver"},
                     {"path": "vehicle.cg.z", "expr": "vehicle.cg.z * (1 + 0.001 * (driver - 70))"}],
            constraints=["vehicle.mass.sprung >= 120",
                         {"expr": "driver <= 100", "message": "no such driver"}])
    plan = expand_sweep(sweep_file(d))
    t = plan.table
    total = t["vehicle.mass.driver"] + t["vehicle.mass.sprung"]
    assert np.allclose(total, 235.0)
    assert np.allclose(t["vehicle.cg.z"], 0.2 * (1 + 0.001 * (t["vehicle.mass.driver"] - 70)))
    assert set(plan.invalid) == {3}
    assert plan.invalid[3].startswith("no such driver (vehicle.mass.driver = 110)")
    assert plan.overrides[0]["vehicle.mass.sprung"] == 185.0


def test_derived_runtime_error_is_an_invalid_run(sweep_file):
    facs = [{"path": "vehicle.mass.driver", "levels": [0.0, 70.0]}]
    d = doc(facs, {"method": "full_factorial"}, derived=[{"path": "vehicle.cg.z", "expr": "14 / driver"}])
    plan = expand_sweep(sweep_file(d))
    assert set(plan.invalid) == {0} and "division by zero" in plan.invalid[0]


# --------------------------------------------------------------------------------------------
# schema errors: one clear message naming file, line and key
# --------------------------------------------------------------------------------------------
def _error(sweep_file, text) -> str:
    f = sweep_file(text)
    with pytest.raises(ConfigError) as e:
        load_sweep_file(f)
    return str(e.value)


def test_bad_factor_path_did_you_mean(sweep_file):
    text = f"""name: t
scenes: [{THESIS}]
factors:
  - path: vehicle.mass.drivr
    levels: [1.0, 2.0]
"""
    msg = _error(sweep_file, text)
    assert ":4: factors[0].path:" in msg
    assert "did you mean 'vehicle.mass.driver'?" in msg
    msg = _error(sweep_file, text.replace("vehicle.mass.drivr", "vehicle.powertrain.gear_ratios[9]"))
    assert "index 9 is past the end" in msg
    msg = _error(sweep_file, text.replace("vehicle.mass.drivr", "roads.seed"))
    assert "did you mean 'road'?" in msg or "did you mean" in msg


@pytest.mark.parametrize("text,expect", [
    ("name: t\nscenes: [S]\nfactor: []\n", ":3: factor: unknown key 'factor' (did you mean 'factors'?)"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, levels: [1.0], range: [0, 1]}\n",
     ":4: factors[0]: give exactly one of levels, range or distribution"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, range: [1.0, .nan]}\n",
     "factors[0].range[1]: expected a finite number"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, range: [5, 1]}\n", "range needs lo < hi"),
    ("name: t\nscenes: [S]\ndesign: {method: lhs, n: -3}\n", ":3: design.n: must be greater than or equal to 1"),
    ("name: t\nscenes: [S]\ndesign: {method: latin}\n", "design.method"),
    ("name: t\nscenes: [S]\nmetrics: [event_tme]\n", ":3: metrics[0]: unknown metric 'event_tme' (did you mean 'event_time'?)"),
    ("name: t\nscenes: [nowhere.yaml]\n", ":2: scenes[0]: scene file 'nowhere.yaml' not found"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, levels: [1.0]}\n"
     "derived:\n  - {path: vehicle.cg.z, expr: \"__import__('os').system('x')\"}\n",
     ":6: derived[0].expr: only the listed functions can be called"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, levels: [1.0]}\n"
     "derived:\n  - {path: vehicle.cg.z, expr: \"drivr * 2\"}\n", "'drivr' is neither a factor name (driver)"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, levels: [1.0]}\n"
     "constraints: [\"driver >\"]\n", ":5: constraints[0]: not a valid expression"),
    ("name: t\nscenes: [S]\nreplicates: {n: 2, roughness_class: C}\n", "roughness_class goes with random_road: true"),
    ("name: t\nscenes: [S, S]\n", "two scenes have the same name"),
    ("name: t\nscenes: [S]\nfactors:\n  - {path: vehicle.mass.driver, levels: [1.0, 1.0]}\n", "listed twice"),
    ("name: t\nscenes: S\n", "scenes: expected a list"),
    ("name: t\nscenes: [S]\nfactors: [{path: vehicle.mass.driver, levels: [1.0]}]\n"
     "factors: []\n", "key 'factors' appears twice"),
])
def test_schema_errors(sweep_file, text, expect):
    msg = _error(sweep_file, text.replace("[S]", f"[{THESIS}]").replace("[S, S]", f"[{THESIS}, {THESIS}]")
                 .replace("scenes: S", f"scenes: {THESIS}"))
    assert expect in msg
    assert "sweep" in msg.split(":")[0]  # starts with the sweep file's name
    assert "Traceback" not in msg


# --------------------------------------------------------------------------------------------
# expressions
# --------------------------------------------------------------------------------------------
def test_expressions_are_safe_and_float():
    vals = {"a": 2.0, "vehicle.powertrain.gear_ratios[2]": 2.5, "dt": 0.001}
    look = vals.__getitem__
    assert Expr("a ** 2 + 3 * a - 1")(look) == 9.0
    assert Expr("min(a, 1) + max(a, 5) + abs(-a) + sqrt(16) + clip(a, 0, 1.5)")(look) == 1 + 5 + 2 + 4 + 1.5
    assert Expr("vehicle.powertrain.gear_ratios[2] * 2")(look) == 5.0
    assert Expr("1 if a > 1 and not a > 3 else 0")(look) == 1.0
    assert Expr("1 < a <= 2")(look) is True
    assert Expr("x + 1", aliases={"x": "a"}).refs == ["a"]
    for bad in ("__import__('os')", "a.__class__", "(lambda: 1)()", "[x for x in (1, 2)]", "open('f')",
                "a[0:1]", "{'k': 1}", "a if", "f'{a}'"):
        with pytest.raises(ExprError):
            Expr(bad)
    with pytest.raises(ExprError, match="too large"):
        Expr("10 ** 10 ** 10")(look)
    with pytest.raises(ExprError, match="division by zero"):
        Expr("a / (a - 2)")(look)
    with pytest.raises(ExprError, match="math domain"):
        Expr("sqrt(-a)")(look)


# --------------------------------------------------------------------------------------------
# resources
# --------------------------------------------------------------------------------------------
def test_memory_estimate_cuts_chunks_and_refuses_traces_that_cannot_fit():
    from ti_vehsim.config.load import load_scene

    accel = load_scene(FS_ACCEL)
    big = launch_bytes(4096, accel)
    assert big > 4096 * 48 * 1024
    assert fit_chunk(4096, accel, budget=big) == 4096
    assert fit_chunk(4096, accel, budget=big // 2) == 1024  # the next capacity bucket that fits
    assert fit_chunk(4096, accel, budget=launch_bytes(10, accel)) < 64
    step = load_scene(SCENES / "fs_step_steer.yaml")  # traced for its step-steer metrics
    one = launch_bytes(1, step)
    assert one > trace_samples(step) * N_CHANNELS * 8
    with pytest.raises(DoesNotFit) as e:
        fit_chunk(64, step, budget=one - 1)
    msg = str(e.value)
    assert "fs_step_steer" in msg and f"{trace_samples(step)} samples x {N_CHANNELS} channels" in msg
    assert parse_bytes("2G") == 2 << 30 and parse_bytes("1500") == 1500 and parse_bytes("3.5MiB") == int(3.5 * 2**20)


def test_shipped_sweeps_load_and_expand():
    files = sorted((ROOT / "sweeps").glob("*.yaml"))
    assert len(files) >= 4
    for f in files:
        load_sweep_file(f)
        plan = expand_sweep(f, limit=50)
        assert plan.n_runs == min(50, plan.n_design_runs) and not plan.invalid, f
    mass = expand_sweep(ROOT / "sweeps" / "thesis_driver_mass.yaml").table
    assert list(mass["vehicle.mass.driver"]) == [float(m) for m in range(0, 121, 10)]
    rpm = expand_sweep(ROOT / "sweeps" / "thesis_upshift_rpm.yaml").table
    assert list(rpm["vehicle.powertrain.upshift_rpm"]) == [7500.0 + 250 * k for k in range(9)]
    assert (rpm["vehicle.mass.driver"] == 70.0).all()
    mc = load_sweep_file(ROOT / "sweeps" / "fs_tolerances_mc.yaml")
    assert mc.spec.design.method == "monte_carlo" and mc.spec.design.n >= 20000


def test_the_plan_hash_of_a_shipped_sweep_is_the_one_earlier_versions_wrote():
    """A sweep started before an upgrade resumes only if its plan hashes as it did (``--resume``
    refuses otherwise): the hash of a shipped Monte-Carlo design as the stores of earlier versions
    hold it (a new numpy stream would change it too, and ``--resume`` says so)."""
    assert expand_sweep(ROOT / "sweeps" / "bench_accel.yaml", limit=1000).hash == \
        "bae791138a81f6c6f1b4ef1ee31c7ecfe04b1fe82e4a0cf2223e653a4ad4b6ce"
