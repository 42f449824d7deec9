"""Tests for the sweep statistics and HTML report (issue 5).

Every statistic is checked against an independent computation with numpy / scipy on the
synthetic results tables built here (known injected effects, the Ishigami function for Sobol).
"""

from __future__ import annotations

import base64
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from ti_vehsim.report import build_report, compute_tables
from ti_vehsim.report import stats as S

MASS, TYRE, DF = "vehicle.mass.driver", "vehicle.tyre", "vehicle.aero.downforce_rear"
TYRE_EFFECT = -0.21  # tyre B is 0.21 s faster on every scene
MASS_SLOPE = 0.004  # s per kg


# --------------------------------------------------------------------------------------------
# synthetic sweeps
# --------------------------------------------------------------------------------------------
def write_sweep(path: Path, df: pd.DataFrame, manifest: dict) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    df.to_parquet(path / "results.parquet", index=False)
    (path / "manifest.json").write_text(json.dumps(manifest))
    return path


def factorial_table(n_rep=4, seed=1, crn=True, tyre_effect=TYRE_EFFECT, fail=(),
                    scenes=("acceleration", "skidpad")) -> pd.DataFrame:
    """Full factorial driver_mass x tyre x downforce (3 levels) x replicates, on 2 scenes.

    event_time = base + MASS_SLOPE*mass + tyre_effect*[tyre B] - 0.0004*downforce + noise, with
    noise = road(seed) + run noise.  With ``crn`` the seed (and so the road noise) depends only
    on the replicate, shared by every design point: common random numbers.  ``fail`` lists
    run_ids that spun."""
    rng = np.random.default_rng(seed)
    rows = []
    run = 0
    masses, tyres, dfs = [0, 30, 60, 90, 120], ["A", "B"], [100.0, 300.0, 500.0]
    base = {"acceleration": 4.0, "skidpad": 5.2}
    for scene in scenes:
        point = 0
        for m in masses:
            for ty in tyres:
                for d in dfs:
                    for r in range(n_rep):
                        s = 1000 + r if crn else int(rng.integers(1 << 30))
                        road = np.random.default_rng(s).normal(0, 0.05)
                        y = (base[scene] + MASS_SLOPE * m + tyre_effect * (ty == "B") - 0.0004 * d
                             + road + rng.normal(0, 0.01))
                        rows.append({"run_id": run, "point": point, "replicate": r, "scene": scene,
                                     "seed": s, MASS: float(m), TYRE: ty, DF: d, "event_time": y,
                                     "peak_ay": 1.4 + 0.001 * d + rng.normal(0, 0.02)
                                     if scene == "skidpad" else np.nan,
                                     "status": "ok", "message": ""})
                        run += 1
                    point += 1
    df = pd.DataFrame(rows)
    for rid in fail:
        df.loc[df["run_id"] == rid, ["status", "message", "event_time", "peak_ay"]] = \
            ["spun", "yaw rate above 3 rad/s at t=2.1 s", np.nan, np.nan]
    return df


def factorial_manifest(n_runs, name="tyre_mass") -> dict:
    return {"sweep": {"name": name}, "sweep_file": f"sweeps/{name}.yaml",
            "factors": [{"path": MASS, "kind": "discrete", "levels": [0, 30, 60, 90, 120]},
                        {"path": TYRE, "kind": "discrete", "levels": ["A", "B"]},
                        {"path": DF, "kind": "continuous", "bounds": [100, 500]}],
            "design": {"method": "full_factorial", "n": n_runs, "seed": 1},
            "scenes": ["acceleration", "skidpad"], "metrics": ["event_time", "peak_ay"],
            "n_runs": n_runs, "chunks_done": [0], "started": "2024-05-01T10:00:00",
            "finished": "2024-05-01T10:02:00", "wall_time_s": 120.5, "version": "0.1.0",
            "git_revision": "abc123", "machine": "test", "arch": "cpu"}


def ishigami(X, a=7.0, b=0.1):
    return np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])


ISHIGAMI_S1 = np.array([0.3139, 0.4424, 0.0])
ISHIGAMI_ST = np.array([0.5576, 0.4424, 0.2437])


def saltelli_table(N=1024, second_order=True, seed=3):
    from SALib.sample import sobol as salib_sample

    names = ["x1", "x2", "x3"]
    problem = {"num_vars": 3, "names": names, "bounds": [[-math.pi, math.pi]] * 3}
    X = salib_sample.sample(problem, N, calc_second_order=second_order, seed=seed)
    df = pd.DataFrame(X, columns=names)
    df.insert(0, "run_id", np.arange(len(df)))
    df.insert(1, "point", np.arange(len(df)))
    df.insert(2, "replicate", 0)
    df.insert(3, "scene", "analytic")
    df.insert(4, "seed", 0)
    df["y"] = ishigami(X)
    df["status"], df["message"] = "ok", ""
    manifest = {"sweep": {"name": "ishigami"},
                "factors": [{"path": n, "kind": "continuous", "bounds": [-math.pi, math.pi]}
                            for n in names],
                "design": {"method": "saltelli", "n": N, "seed": seed},
                "scenes": ["analytic"], "metrics": ["y"], "n_runs": len(df)}
    return df, manifest


def lhs_table(n=400, seed=5):
    from scipy.stats import qmc

    X = qmc.LatinHypercube(d=3, seed=seed).random(n)
    X = qmc.scale(X, [0, 0.25, 3.0], [500, 0.35, 5.0])
    cols = ["vehicle.aero.downforce_rear", "vehicle.cg.z", "vehicle.powertrain.final_drive"]
    rng = np.random.default_rng(seed)
    y = 20 - 0.004 * X[:, 0] + 30 * X[:, 1] + 0.0 * X[:, 2] + rng.normal(0, 0.1, n)
    df = pd.DataFrame(X, columns=cols)
    df.insert(0, "run_id", np.arange(n))
    df.insert(1, "point", np.arange(n))
    df.insert(2, "replicate", 0)
    df.insert(3, "scene", "autocross")
    df.insert(4, "seed", rng.integers(1 << 30, size=n))
    df["event_time"] = y
    df["status"], df["message"] = "ok", ""
    manifest = {"sweep": {"name": "lhs"},
                "factors": [{"path": c, "kind": "continuous"} for c in cols],
                "design": {"method": "lhs", "n": n}, "scenes": ["autocross"],
                "metrics": ["event_time"], "n_runs": n}
    return df, manifest


@pytest.fixture(scope="module")
def fact():
    df = factorial_table(fail=(7, 8, 61))
    return S._normalise(df), [MASS, TYRE, DF]


# --------------------------------------------------------------------------------------------
# summary and failures
# --------------------------------------------------------------------------------------------
def test_summary_stats_match_numpy(fact):
    df, facs = fact
    t = S.summary_stats(df, ["event_time", "peak_ay"])
    assert set(zip(t["scene"], t["metric"])) == {("acceleration", "event_time"),
                                                 ("skidpad", "event_time"), ("skidpad", "peak_ay")}
    for _, r in t.iterrows():
        sel = df[(df["scene"] == r["scene"]) & (df["status"] == "ok")][r["metric"]].dropna().to_numpy()
        assert r["n_ok"] == len(sel)
        assert r["n_runs"] == (df["scene"] == r["scene"]).sum()
        np.testing.assert_allclose(r["mean"], sel.mean())
        np.testing.assert_allclose(r["std"], sel.std(ddof=1))
        np.testing.assert_allclose(r["median"], np.median(sel))
        for p in (5, 25, 75, 95):
            np.testing.assert_allclose(r[f"p{p}"], np.percentile(sel, p))
        np.testing.assert_allclose([r["min"], r["max"]], [sel.min(), sel.max()])


def test_failures_listed(fact):
    df, facs = fact
    f = S.failure_summary(df)
    spun = f[f["status"] == "spun"]
    assert spun["count"].sum() == 3
    acc = f[(f["scene"] == "acceleration") & (f["status"] == "spun")].iloc[0]
    assert acc["count"] == 3 and acc["share"] == pytest.approx(3 / 120)
    assert "yaw rate" in acc["example_message"]
    fr = S.failed_runs(df, facs)
    assert list(fr["run_id"]) == [7, 8, 61]
    assert {MASS, TYRE, DF, "status", "message", "seed"} <= set(fr.columns)
    np.testing.assert_allclose(fr[MASS], df.set_index("run_id").loc[[7, 8, 61], MASS])


# --------------------------------------------------------------------------------------------
# main effects and interactions
# --------------------------------------------------------------------------------------------
def test_main_effects_levels_and_bins():
    df, man = lhs_table()
    df = S._normalise(df)
    facs = [f["path"] for f in man["factors"]]
    me = S.main_effects(df, facs, ["event_time"], n_bins=5)
    f = facs[1]
    m = me[me["factor"] == f]
    assert m["binned"].all() and len(m) == 5
    bins = pd.qcut(df[f], 5)  # independent binning
    for (_, r), (_, grp) in zip(m.iterrows(), df.groupby(bins, observed=True)):
        y = grp["event_time"].to_numpy()
        assert r["n"] == len(y)
        np.testing.assert_allclose(r["mean"], y.mean())
        np.testing.assert_allclose(r["x"], grp[f].mean())
        half = sps.t.ppf(0.975, len(y) - 1) * y.std(ddof=1) / np.sqrt(len(y))
        np.testing.assert_allclose([r["ci_lo"], r["ci_hi"]], [y.mean() - half, y.mean() + half])
    # the injected slope of 30 s per m of CG height shows in the binned means
    slope = np.polyfit(m["x"], m["mean"], 1)[0]
    assert 25 < slope < 35


def test_main_effects_discrete_levels(fact):
    df, facs = fact
    info = {f["path"]: f for f in factorial_manifest(0)["factors"]}
    me = S.main_effects(df, facs, ["event_time"], info)
    m = me[(me["scene"] == "acceleration") & (me["factor"] == TYRE)]
    assert list(m["level"]) == ["A", "B"] and not m["binned"].any()
    ok = df[(df["scene"] == "acceleration") & (df["status"] == "ok")]
    for _, r in m.iterrows():
        y = ok[ok[TYRE] == r["level"]]["event_time"].to_numpy()
        lo, hi = sps.t.interval(0.95, len(y) - 1, loc=y.mean(), scale=sps.sem(y))
        np.testing.assert_allclose([r["n"], r["mean"], r["ci_lo"], r["ci_hi"]], [len(y), y.mean(), lo, hi])


def test_interactions_find_injected_pair():
    rng = np.random.default_rng(0)
    a, b, c = np.repeat([0.0, 1, 2], 40), np.tile(np.repeat([0.0, 1], 20), 3), rng.uniform(0, 1, 120)
    y = a * b + 0.3 * c + rng.normal(0, 0.05, 120)
    df = S._normalise(pd.DataFrame({"f.a": a, "f.b": b, "f.c": c, "y": y, "point": np.arange(120)}))
    pairs, cells = S.interactions(df, ["f.a", "f.b", "f.c"], ["y"])
    top = pairs.iloc[0]
    assert {top["factor_a"], top["factor_b"]} == {"f.a", "f.b"}
    # independent two-way ANOVA on a balanced 3x2 design: SS_AB = n * sum (cell - row - col + grand)^2
    t = pd.DataFrame({"a": a, "b": b, "y": y})
    cm = t.groupby(["a", "b"])["y"].mean().unstack()
    g = y.mean()
    resid = cm.sub(cm.mean(axis=1), axis=0).sub(cm.mean(axis=0), axis=1) + g
    ss_ab = 20 * float((resid.to_numpy() ** 2).sum())
    np.testing.assert_allclose(top["ss_interaction"], ss_ab, rtol=1e-9)
    np.testing.assert_allclose(top["interaction_share"], ss_ab / ((y - g) ** 2).sum(), rtol=1e-9)
    ss_e = ((t["y"] - t.groupby(["a", "b"])["y"].transform("mean")) ** 2).sum()
    f_ind = (ss_ab / 2) / (ss_e / (120 - 6))
    np.testing.assert_allclose(top["f_stat"], f_ind, rtol=1e-9)
    np.testing.assert_allclose(top["p_value"], sps.f.sf(f_ind, 2, 114), rtol=1e-6, atol=1e-300)
    c = cells[(cells["factor_a"] == top["factor_a"]) & (cells["factor_b"] == top["factor_b"])]
    assert len(c) == 6 and c["n"].sum() == 120
    for _, r in c.iterrows():
        ia, ib = (r["x_a"], r["x_b"]) if top["factor_a"] == "f.a" else (r["x_b"], r["x_a"])
        np.testing.assert_allclose(r["mean"], cm.loc[ia, ib])


# --------------------------------------------------------------------------------------------
# sensitivity
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("second_order", [True, False])
def test_sobol_recovers_ishigami(second_order):
    df, man = saltelli_table(N=1024, second_order=second_order)
    if not second_order:
        man["design"]["calc_second_order"] = False
    s = S.sensitivity(S._normalise(df), ["x1", "x2", "x3"], ["y"], man["design"])
    assert (s["method"] == "sobol").all()
    s = s.set_index("factor").loc[["x1", "x2", "x3"]]
    for i, f in enumerate(["x1", "x2", "x3"]):
        assert s.loc[f, "S1_lo"] <= ISHIGAMI_S1[i] <= s.loc[f, "S1_hi"], (f, s.loc[f].to_dict())
        assert s.loc[f, "ST_lo"] <= ISHIGAMI_ST[i] <= s.loc[f, "ST_hi"], (f, s.loc[f].to_dict())
    assert list(s.sort_values("rank").index) == ["x1", "x2", "x3"]  # ranked by ST


def test_sobol_structure_inferred_and_failed_runs_fall_back():
    df, man = saltelli_table(N=256, second_order=True)
    s = S.sensitivity(S._normalise(df), ["x1", "x2", "x3"], ["y"], {"method": "saltelli"})
    assert (s["method"] == "sobol").all()
    df.loc[5, "status"], df.loc[5, "y"] = "diverged", np.nan
    s = S.sensitivity(S._normalise(df), ["x1", "x2", "x3"], ["y"], man["design"])
    assert (s["method"] == "src").all() and s["note"].str.contains("Sobol not possible").all()


def test_src_and_spearman_match_independent_ols():
    df, man = lhs_table()
    facs = [f["path"] for f in man["factors"]]
    s = S.sensitivity(S._normalise(df), facs, ["event_time"], man["design"]).set_index("factor")
    X = df[facs].to_numpy()
    y = df["event_time"].to_numpy()
    Z = sps.zscore(X, ddof=1)
    zy = sps.zscore(y, ddof=1)
    D = np.column_stack([np.ones(len(y)), Z])
    beta = np.linalg.solve(D.T @ D, D.T @ zy)
    res = zy - D @ beta
    cov = (res @ res) / (len(y) - 4) * np.linalg.inv(D.T @ D)
    half = sps.t.ppf(0.975, len(y) - 4) * np.sqrt(np.diag(cov))
    for j, f in enumerate(facs):
        np.testing.assert_allclose(s.loc[f, "src"], beta[j + 1], rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(s.loc[f, "src_hi"] - s.loc[f, "src"], half[j + 1], rtol=1e-8)
        rho, p = sps.spearmanr(X[:, j], y)
        np.testing.assert_allclose([s.loc[f, "spearman"], s.loc[f, "spearman_p"]], [rho, p])
    np.testing.assert_allclose(s["r2"].iloc[0], 1 - (res @ res) / (zy @ zy))
    # downforce and CG height matter, final drive does not (its CI covers 0)
    assert s.loc["vehicle.powertrain.final_drive", "rank"] == 3
    assert s.loc["vehicle.powertrain.final_drive", "src_lo"] < 0 < s.loc["vehicle.powertrain.final_drive", "src_hi"]
    assert s.loc["vehicle.aero.downforce_rear", "src"] < 0 < s.loc["vehicle.cg.z", "src"]


def test_src_two_level_categorical_as_indicator(fact):
    df, facs = fact
    s = S.sensitivity(df, facs, ["event_time"], {"method": "full_factorial"})
    s = s[s["scene"] == "acceleration"].set_index("factor")
    assert s.loc[TYRE, "note"] == "indicator B vs A" and s.loc[TYRE, "src"] < 0
    ok = df[(df["scene"] == "acceleration") & (df["status"] == "ok")]
    X = np.column_stack([ok[MASS], (ok[TYRE] == "B").astype(float), ok[DF]])
    Z = sps.zscore(X, ddof=1)
    zy = sps.zscore(ok["event_time"].to_numpy(), ddof=1)
    beta = np.linalg.lstsq(np.column_stack([np.ones(len(zy)), Z]), zy, rcond=None)[0]
    np.testing.assert_allclose(s.loc[[MASS, TYRE, DF], "src"], beta[1:], rtol=1e-9)
    assert list(s.sort_values("rank").index) == [MASS, TYRE, DF]


# --------------------------------------------------------------------------------------------
# comparisons
# --------------------------------------------------------------------------------------------
def test_injected_effect_detected_paired(fact):
    df, facs = fact
    c = S.compare_factor_levels(df, TYRE, ["event_time"], factors=facs)
    assert len(c) == 2 and c["paired"].all() and (c["test"] == "paired t").all()
    for _, r in c.iterrows():
        assert r["significant"] and r["better"] == "variant"
        assert r["ci_lo"] <= TYRE_EFFECT <= r["ci_hi"] and r["diff"] < 0
        assert "faster" in r["verdict"] and r["verdict"].startswith(f"{TYRE}=B is 0.2")
        # independent pairing on (replicate, mass, downforce), dropping pairs with a failed run
        g = df[df["scene"] == r["scene"]]
        a = g[g[TYRE] == "A"].set_index(["replicate", MASS, DF])
        b = g[g[TYRE] == "B"].set_index(["replicate", MASS, DF]).loc[a.index]
        keep = (a["status"] == "ok").to_numpy() & (b["status"] == "ok").to_numpy()
        ya, yb = a["event_time"].to_numpy()[keep], b["event_time"].to_numpy()[keep]
        d = yb - ya
        t = sps.ttest_rel(yb, ya)
        np.testing.assert_allclose([r["n_baseline"], r["diff"], r["t_stat"], r["p_value"]],
                                   [len(d), d.mean(), t.statistic, t.pvalue], rtol=1e-10)
        np.testing.assert_allclose(r["effect_size"], d.mean() / d.std(ddof=1))
        # the bootstrap CI agrees with the t-interval of the mean difference
        lo, hi = sps.t.interval(0.95, len(d) - 1, loc=d.mean(), scale=sps.sem(d))
        np.testing.assert_allclose([r["ci_lo"], r["ci_hi"]], [lo, hi], atol=0.2 * (hi - lo))
        np.testing.assert_allclose([r["ci_lo"], r["ci_hi"]], _boot_ci(d), rtol=1e-12)


def _boot_ci(d, seed=0):
    res = sps.bootstrap((d,), np.mean, n_resamples=4999, method="percentile",
                        rng=np.random.default_rng(seed))
    return res.confidence_interval.low, res.confidence_interval.high


def test_injected_effect_detected_welch():
    df = S._normalise(factorial_table(crn=False, seed=2))
    c = S.compare_factor_levels(df, TYRE, ["event_time"], factors=[MASS, TYRE, DF])
    assert (~c["paired"]).all() and (c["test"] == "Welch t").all()
    for _, r in c.iterrows():
        g = df[df["scene"] == r["scene"]]
        a, b = g[g[TYRE] == "A"]["event_time"].to_numpy(), g[g[TYRE] == "B"]["event_time"].to_numpy()
        t = sps.ttest_ind(b, a, equal_var=False)
        sp = np.sqrt(((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / (len(a) + len(b) - 2))
        np.testing.assert_allclose([r["diff"], r["t_stat"], r["p_value"], r["effect_size"]],
                                   [b.mean() - a.mean(), t.statistic, t.pvalue, (b.mean() - a.mean()) / sp])
        assert r["significant"] and r["ci_lo"] <= TYRE_EFFECT <= r["ci_hi"]
        assert "faster" in r["verdict"]


def test_identical_designs_no_significant_difference(tmp_path):
    # same design, independent noise (different seeds): no real difference
    a = S._normalise(factorial_table(seed=10, crn=False))
    b = S._normalise(factorial_table(seed=11, crn=False))
    c = S.compare_sweeps(a, b, ["event_time", "peak_ay"], "A", "B")
    assert len(c) == 3 and (~c["paired"]).all()
    assert (~c["significant"]).all(), c[["p_value", "verdict"]]
    assert c["verdict"].str.startswith("no significant difference").all()
    assert ((c["ci_lo"] < 0) & (c["ci_hi"] > 0)).all()
    # the very same table compared with itself: paired, exactly zero difference
    c = S.compare_sweeps(a, a.copy(), ["event_time"], "A", "A again")
    assert c["paired"].all() and (c["diff"] == 0).all() and (c["p_value"] == 1).all()
    assert (~c["significant"]).all() and c["verdict"].str.startswith("no significant").all()


def test_compare_sweeps_paired_with_crn():
    a = S._normalise(factorial_table(seed=20, tyre_effect=0.0))
    b = a.copy()
    b["event_time"] = b["event_time"] + 0.05 + np.random.default_rng(1).normal(0, 0.01, len(b))
    c = S.compare_sweeps(a, b, ["event_time"], "base", "heavier")
    assert c["paired"].all() and c["significant"].all() and (c["better"] == "baseline").all()
    assert ((c["ci_lo"] < 0.05) & (c["ci_hi"] > 0.05)).all()
    assert c["verdict"].str.match(r"heavier is 0\.0[45]\d* s slower than base on ").all()


def test_verdict_wording():
    r = S._finish({"diff": -0.21, "ci_lo": -0.25, "ci_hi": -0.17, "p_value": 1e-5, "paired": True,
                   "n_baseline": 10, "n_variant": 10}, kind="sweep", factor="", baseline="A",
                  variant="variant B", scene="autocross", metric="event_time", alpha=0.05,
                  confidence=0.95, lower_is_better=None, units=None)
    assert r["verdict"] == "variant B is 0.21 s faster than A on autocross (event_time) (95% CI 0.17–0.25 s, p<0.001)"
    r = S._finish({"diff": 0.3, "ci_lo": 0.1, "ci_hi": 0.5, "p_value": 0.012, "paired": False,
                   "n_baseline": 10, "n_variant": 10}, kind="sweep", factor="", baseline="A",
                  variant="B", scene="skidpad", metric="peak_ay", alpha=0.05, confidence=0.95,
                  lower_is_better={"peak_ay": False}, units={"peak_ay": "g"})
    assert r["better"] == "variant"
    assert r["verdict"] == "B is 0.3 g higher (better) than A on skidpad (peak_ay) (95% CI 0.1–0.5 g, p=0.012)"


# --------------------------------------------------------------------------------------------
# best designs and Pareto
# --------------------------------------------------------------------------------------------
def test_best_designs_and_pareto(fact):
    df, facs = fact
    b = S.best_designs(df, facs, ["event_time", "peak_ay"], n=5, lower_is_better={"peak_ay": False},
                       results_dir="runs/x")
    acc = b[(b["scene"] == "acceleration") & (b["metric"] == "event_time")]
    g = df[df["scene"] == "acceleration"]
    bad = set(g.loc[g["status"] != "ok", "point"])
    means = g[g["status"] == "ok"].groupby("point")["event_time"].mean().drop(index=list(bad))
    exp = means.sort_values().head(5)
    assert list(acc["point"]) == list(exp.index)
    np.testing.assert_allclose(acc["mean"], exp.to_numpy())
    top = acc.iloc[0]
    assert top[TYRE] == "B" and top[MASS] == 0 and top[DF] == 500
    assert top["replay"] == f"ti-vehsim replay runs/x --run {top['run_id']}"
    assert df.set_index("run_id").loc[top["run_id"], "point"] == top["point"]
    sk = b[(b["scene"] == "skidpad") & (b["metric"] == "peak_ay")]
    assert sk["mean"].is_monotonic_decreasing  # higher is better for peak_ay
    # Pareto: acceleration time vs skidpad time, brute force
    p = S.pareto_front(df, facs, ("acceleration", "event_time"), ("skidpad", "event_time"))
    A = df[(df.scene == "acceleration") & (df.status == "ok")].groupby("point")["event_time"].mean()
    B = df[(df.scene == "skidpad") & (df.status == "ok")].groupby("point")["event_time"].mean()
    both = pd.concat([A, B], axis=1, join="inner").to_numpy()
    front = {pt for pt, (x, y) in zip(A.index.intersection(B.index), both)
             if not any((o[0] <= x and o[1] <= y and (o[0] < x or o[1] < y)) for o in both)}
    assert set(p.loc[p["on_front"], "point"]) == front


# --------------------------------------------------------------------------------------------
# the rendered report
# --------------------------------------------------------------------------------------------
def _html_numbers(html_text):
    return set(re.findall(r"<td>([^<]*)</td>", html_text))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("rep")
    df = factorial_table(fail=(7, 8, 61))
    d = write_sweep(root / "sweep_a", df, factorial_manifest(len(df)))
    df2 = factorial_table(seed=4, tyre_effect=TYRE_EFFECT)
    df2["event_time"] += 0.1  # the variant sweep is 0.1 s slower
    d2 = write_sweep(root / "sweep_b", df2, factorial_manifest(len(df2), name="heavier"))
    out = build_report(d, compare_dir=d2, out=root / "out" / "report.html")
    return out, d, d2, df


def test_report_files_and_self_contained(report):
    out, d, d2, df = report
    text = out.read_text()
    assert out.name == "report.html" and (out.parent / "summary.md").exists()
    assert (out.parent / "summary.csv").exists()
    assert not re.search(r"(src|href)\s*=\s*['\"](?!data:|#)", text)  # only data: URIs and anchors
    assert "http://" not in text and "https://" not in text and "<script" not in text
    imgs = re.findall(r"src=\"data:image/png;base64,([A-Za-z0-9+/=]+)\"", text)
    assert len(imgs) >= 10
    for b in imgs:
        assert base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n"
    for section in ("Overview", "Distributions", "Main effects", "Sensitivity", "Comparisons",
                    "Best designs", "Pareto front", "Thesis figures", "Time to 100 m vs driver mass"):
        assert section in text


def test_report_lists_failed_runs(report):
    out, d, d2, df = report
    text = out.read_text()
    assert "Failed runs (3)" in text and text.count("yaw rate above 3 rad/s") >= 3
    cells = _html_numbers(text)
    for rid in (7, 8, 61):
        row = df[df["run_id"] == rid].iloc[0]
        assert re.search(rf"<tr><td>{rid}</td><td>{row['scene']}</td><td>{row['point']}</td>"
                         rf"<td>{row['replicate']}</td><td>{row['seed']}</td><td>spun</td>", text)
    assert "spun" in cells


def test_report_numbers_match_independent_computation(report):
    out, d, d2, df = report
    text = out.read_text()
    cells = _html_numbers(text)
    ok = df[df["status"] == "ok"]
    csv = pd.read_csv(out.parent / "summary.csv")
    for scene, metric in [("acceleration", "event_time"), ("skidpad", "event_time"), ("skidpad", "peak_ay")]:
        v = ok[ok["scene"] == scene][metric].dropna().to_numpy()
        row = csv[(csv["scene"] == scene) & (csv["metric"] == metric)].iloc[0]
        expect = {"mean": v.mean(), "std": v.std(ddof=1), "median": np.median(v), "min": v.min(),
                  "max": v.max(), **{f"p{p}": np.percentile(v, p) for p in (5, 25, 75, 95)}}
        for k, x in expect.items():
            np.testing.assert_allclose(row[k], x)
            assert S.fmt_num(x) in cells, (scene, metric, k)
    # thesis figure table: mean and CI of event_time per driver-mass level on acceleration
    acc = ok[ok["scene"] == "acceleration"]
    for m, grp in acc.groupby(MASS):
        y = grp["event_time"].to_numpy()
        lo, hi = sps.t.interval(0.95, len(y) - 1, loc=y.mean(), scale=sps.sem(y))
        for x in (y.mean(), y.std(ddof=1), lo, hi):
            assert S.fmt_num(x) in cells
    # comparison of the two sweeps: same seeds per (point, replicate) -> paired on the runs that
    # are ok in both; the variant is ~0.1 s slower
    b = pd.read_parquet(d2 / "results.parquet")
    for scene in ("acceleration", "skidpad"):
        m = df[df["scene"] == scene].merge(b[b["scene"] == scene], on=["point", "replicate"])
        assert (m["seed_x"] == m["seed_y"]).all()
        m = m[(m["status_x"] == "ok") & (m["status_y"] == "ok")]
        ya, yb = m["event_time_x"].to_numpy(), m["event_time_y"].to_numpy()
        t = sps.ttest_rel(yb, ya)
        dz = (yb - ya).mean() / (yb - ya).std(ddof=1)
        for x in (yb.mean() - ya.mean(), t.statistic, dz, ya.mean(), yb.mean()):
            assert S.fmt_num(x) in cells
        assert re.search(rf"heavier is 0\.\d+ s slower than tyre_mass on {scene} \(event_time\)", text)
    # tyre comparison verdict with paired numbers
    assert re.search(rf"{re.escape(TYRE)}=B is 0\.2\d* s faster than {re.escape(TYRE)}=A on acceleration", text)
    # best designs: replay command for the best acceleration point
    g = ok[ok["scene"] == "acceleration"]
    bad = set(df[(df["scene"] == "acceleration") & (df["status"] != "ok")]["point"])
    means = g.groupby("point")["event_time"].mean().drop(index=list(bad)).sort_values()
    assert S.fmt_num(means.iloc[0]) in cells
    best_runs = g[g["point"] == means.index[0]]
    rid = best_runs.loc[(best_runs["event_time"] - means.iloc[0]).abs().idxmin(), "run_id"]
    assert f"<code>ti-vehsim replay {d} --run {rid}</code>" in text
    md = (out.parent / "summary.md").read_text()
    assert f"`ti-vehsim replay {d} --run {rid}`" in md and "faster" in md


def test_report_saltelli_and_defaults(tmp_path):
    df, man = saltelli_table(N=128)
    d = write_sweep(tmp_path / "ish", df, man)
    out = build_report(d, metrics=["y"])
    assert out == d / "report.html"
    t = compute_tables(S.load_sweep(d, ["y"]))
    s = t["sensitivity"]
    text = out.read_text()
    assert (s["method"] == "sobol").all() and "Sobol index" not in text  # label is in the PNG
    cells = _html_numbers(text)
    for x in list(s["S1"]) + list(s["ST"]) + list(s["ST_lo"]):
        assert S.fmt_num(x) in cells
    assert "no discrete factor" in text.lower()


def test_report_without_manifest_and_all_failed_scene(tmp_path):
    df = factorial_table(n_rep=2, scenes=("acceleration",))
    df.loc[df[MASS] == 120, ["status", "message", "event_time"]] = ["timeout", "t > 30 s", np.nan]
    d = tmp_path / "nomani"
    d.mkdir()
    df.to_parquet(d / "results.parquet", index=False)
    out = build_report(d, out=tmp_path / "r")
    assert out == tmp_path / "r" / "report.html"
    text = out.read_text()
    assert "timeout" in text and f"Failed runs ({(df[MASS] == 120).sum()})" in text


def test_every_table_cell_comes_from_the_stats_tables(report):
    """The renderer shows the stats DataFrames verbatim: every cell of every HTML table is a
    formatted value of a table returned by compute_tables (checked against numpy/scipy above)
    or of the manifest."""
    out, d, d2, df = report
    sweep, other = S.load_sweep(d), S.load_sweep(d2)
    t = compute_tables(sweep, other, results_label=str(d))
    allowed = {"", "–"}
    for name, tab in t.items():
        for col in tab.columns:
            allowed.add(str(col))
            for v in tab[col]:
                allowed.add(S.fmt_num(v) if not isinstance(v, str) else v)
    man = factorial_manifest(len(df))
    allowed |= {str(v) for v in man.values() if not isinstance(v, (dict, list))}
    allowed |= {S.fmt_num(v) for v in man.values() if isinstance(v, (int, float))}
    for f in man["factors"]:
        allowed |= {f["path"], f["kind"], str(f.get("bounds", f.get("levels"))),
                    str(df[f["path"]].nunique())}
    text = out.read_text()
    cells = [html_unescape(c) for c in re.findall(r"<td[^>]*>(?:<code>)?([^<]*)(?:</code>)?</td>", text)]
    overview = {"tyre_mass", "sweeps/tyre_mass.yaml", str(d), "acceleration, skidpad",
                "method=full_factorial, n=240, seed=1", "event_time, peak_ay", "240", "3",
                f"heavier ({d2}), 240 runs"}
    unexplained = {c for c in cells if c not in allowed and c not in overview}
    assert unexplained == set()
    assert len(cells) > 500


def html_unescape(s):
    import html
    return html.unescape(s)


def test_report_all_runs_failed(tmp_path):
    df = factorial_table(n_rep=1, scenes=("acceleration",))
    df["status"], df["message"], df["event_time"], df["peak_ay"] = "diverged", "NaN state", np.nan, np.nan
    d = write_sweep(tmp_path / "bad", df, factorial_manifest(len(df)))
    text = build_report(d).read_text()
    assert f"Failed runs ({len(df)})" in text and text.count("NaN state") >= len(df)
