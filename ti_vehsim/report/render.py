"""Render a sweep's statistics (``stats.py``) as one self-contained HTML file plus tables.

``build_report(DIR)`` writes ``report.html`` (plots embedded as base64 PNGs, no scripts, no
external URLs: it opens offline from a file), ``summary.md``, ``summary.csv``,
``sensitivity.csv`` (what a unit of each factor is worth) and, for a scored sweep,
``points.csv`` (competition points per design point) next to it.  Every number in the HTML
comes verbatim from a ``DataFrame`` returned by :func:`compute_tables`.

The report reads top down as a decision: what each factor is worth (in the metric's units and
in points), the points ranking, the best designs and the Pareto front; the statistics behind
them (distributions, main effects, sensitivity indices, comparisons) follow.  Each figure is
drawn once, for all its panels; metrics that are constant on a scene, have no data there or do
not apply to it (an understeer gradient off the steady-state circle) are left out of the plots.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import scoring as SC
from . import stats as S

__all__ = ["build_report", "make_report", "Report", "compute_tables", "THESIS_FACTORS"]

#: factor path -> (what the factor is, x-axis label) for the thesis figures (metric event_time)
THESIS_FACTORS = {
    "vehicle.mass.driver": ("driver mass", "driver mass (kg)"),
    "vehicle.powertrain.upshift_rpm": ("upshift rpm", "upshift speed (rpm)"),
}
THESIS_METRIC = "event_time"
POINTS_SCENE = "points"  # the pseudo-scene of per-point competition points
_MAX_FAILED_ROWS = 500
_MAX_FACTORS = 6
_MAX_HIST = 12
_MAX_FOREST = 6
_DPI = 80
_MAX_VARIANTS = 10
_MAX_LEVELS_COMPARED = 3  # numeric discrete factors with more levels get slopes, not level pairs


# --------------------------------------------------------------------------------------------
# progress
# --------------------------------------------------------------------------------------------
class _Progress:
    """One line on stderr per stage (rewritten in place on a terminal)."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled, self.total, self.k = enabled, total, 0
        self.tty = enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, what: str) -> None:
        if not self.enabled:
            return
        self.k += 1
        line = f"report: {what} ({min(self.k, self.total)}/{self.total}, {time.perf_counter() - self.t0:.1f} s)"
        sys.stderr.write(("\r\x1b[K" + line) if self.tty else line + "\n")
        sys.stderr.flush()

    def done(self, path) -> None:
        if self.enabled:
            line = f"report: wrote {path} in {time.perf_counter() - self.t0:.1f} s"
            sys.stderr.write(("\r\x1b[K" + line + "\n") if self.tty else line + "\n")
            sys.stderr.flush()


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------
def _rows(df: pd.DataFrame, mask) -> pd.DataFrame:
    """The rows of ``df`` where ``mask`` (a list of bools, possibly empty) is true."""
    return df.loc[np.asarray(mask, dtype=bool).reshape(-1)].reset_index(drop=True)


def _squared(unit: str) -> str:
    return "-" if unit in ("", "-") else (f"{unit}^2" if "/" not in unit and " " not in unit else f"({unit})^2")


def _short(path: str) -> str:
    return path[len("vehicle."):] if path.startswith("vehicle.") else path


def _headlines(sweep: S.Sweep, shown: Mapping[str, list[str]], lower_is_better,
               scoring: SC.Scoring | None) -> dict[str, str]:
    """The metric each scene is judged by: its scored event's metric, else the first of the
    scene's own metrics that is shown, else the first shown metric with a better direction."""
    own = sweep.scene_metrics
    scored = {scene: metric for scene, metric in (scoring.events.values() if scoring else ())}
    out = {}
    for scene, mets in shown.items():
        if not mets:
            continue
        cands = ([scored[scene]] if scene in scored else []) + list(own.get(scene) or []) \
            + [m for m in mets if S.direction(m, lower_is_better)] + mets
        out[scene] = next(m for m in cands if m in mets)
    return out


def _spans(df: pd.DataFrame, factors: Sequence[str]) -> dict[str, float]:
    out = {}
    for f in factors:
        if S._is_numeric(df[f]):
            v = df[f].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if len(v):
                out[f] = float(v.max() - v.min())
    return out


def _shown_summary(summary: pd.DataFrame, units) -> pd.DataFrame:
    """The summary in the units people read (km/h, g, deg), with a unit column."""
    out = summary.copy()
    vals = [c for c in ("mean", "std", "min", "p5", "p25", "median", "p75", "p95", "max") if c in out.columns]
    scale = np.array([S.shown_unit(m, units)[1] for m in out["metric"]], dtype=float)
    for c in vals:
        out[c] = out[c].to_numpy(dtype=float) * scale
    out.insert(2, "unit", [S.shown_unit(m, units)[0] for m in out["metric"]])
    return out


def _points_frame(results: pd.DataFrame, factors: Sequence[str], pts: pd.DataFrame,
                  scoring: SC.Scoring) -> pd.DataFrame:
    """The points table shaped like a results table (one ok row per design point on the
    pseudo-scene ``points``), for the same statistics as the runs."""
    scene0 = scoring.events[next(e for e in SC.TIME_EVENTS if e in scoring.events)][0]
    first = results[results["scene"] == scene0].sort_values(["replicate", "run_id"]).drop_duplicates("point")
    run_of = first.set_index("point")["run_id"]
    df = pts.drop(columns=["rank"]).copy()
    df.insert(0, "scene", POINTS_SCENE)
    df["run_id"] = run_of.reindex(df["point"]).to_numpy()
    df["replicate"], df["seed"], df["status"], df["message"] = 0, 0, "ok", ""
    return df


def _decision(slopes: pd.DataFrame, headline: Mapping[str, str]) -> pd.DataFrame:
    """The table at the top: the headline metric of each scene (and total points) per factor step."""
    d = _rows(slopes, [(s == POINTS_SCENE and m == "points_total") or headline.get(s) == m
                       for s, m in zip(slopes["scene"], slopes["metric"])])
    out = pd.DataFrame({
        "scene": d["scene"], "metric": d["metric"], "factor": d["factor"], "per": d["per_label"],
        "change": d["effect"], "ci_low": d["effect_low"], "ci_high": d["effect_high"],
        "unit": d["effect_unit"], "p": d["p_value"], "n": d["n"], "method": d["method"]})
    return out.reset_index(drop=True)


def compute_tables(sweep: S.Sweep, compare: S.Sweep | None = None, *,
                   lower_is_better: Mapping | None = None, units: Mapping | None = None,
                   top_n: int = 10, pareto: Sequence[tuple[str, str]] | None = None,
                   confidence: float = 0.95, seed: int = 0,
                   results_label: str | None = None, scoring=None,
                   progress=None) -> dict[str, pd.DataFrame]:
    """All tables the report shows, keyed by section.  The renderer uses them verbatim.

    ``scoring``: a ``scoring:`` block (mapping or :class:`ti_vehsim.scoring.ScoringSpec`) that
    replaces the sweep's own; ``progress``: a callable taking a stage name."""
    step = progress or (lambda what: None)
    df, facs, mets = sweep.results, sweep.factors, sweep.metrics
    label = results_label if results_label is not None else str(sweep.path)
    t: dict[str, pd.DataFrame] = {}
    notes: list[str] = []

    rel = S.relevance(df, mets, sweep.scene_metrics)
    shown = S.shown_metrics(rel)
    t["relevance"] = rel
    for status, what in (("constant", "constant"), ("not for this scene", "not measured by this scene")):
        r = rel[rel["status"] == status]
        if len(r):
            parts = [f"{m} on {s}" + (f" = {S.fmt_num(v)}" if status == "constant" else "")
                     for s, m, v in zip(r["scene"], r["metric"], r["value"])]
            notes.append(f"Left out of the plots and rankings, {what}: " + "; ".join(parts) + ".")
    empty = [m for m, g in rel.groupby("metric", sort=False) if (g["status"] == "no data").all()]
    if empty:  # a metric a scene does not produce (skidpad_time off the skidpad) needs no note
        notes.append("No ok run has a value of: " + ", ".join(empty) + ".")
    warned = sweep.manifest.get("step_notes")  # what the sweep warned of as it started
    notes += [str(n) for n in warned] if isinstance(warned, list) else []
    sc = SC.from_manifest(sweep.manifest, sweep.scenes, list(df.columns), scoring)  # all recorded metrics
    head = _headlines(sweep, shown, lower_is_better, sc)
    t["headline"] = pd.DataFrame({"scene": list(head), "metric": list(head.values())})
    spans = _spans(df, facs)

    t["factors"] = pd.DataFrame([{
        "factor": f, "unit": S.factor_unit(f) or "–", "kind": sweep.factor_info.get(f, {}).get("kind", ""),
        "bounds / levels": str(sweep.factor_info.get(f, {}).get("bounds", sweep.factor_info.get(f, {}).get("levels", ""))),
        "distinct values": int(df[f].nunique())} for f in facs],
        columns=["factor", "unit", "kind", "bounds / levels", "distinct values"])
    summary = S.summary_stats(df, mets)
    keep = set(zip(rel.loc[rel["status"].isin(["shown", "constant"]), "scene"],
                   rel.loc[rel["status"].isin(["shown", "constant"]), "metric"]))
    summary = _rows(summary, [(s, m) in keep for s, m in zip(summary["scene"], summary["metric"])])
    summary.insert(2, "unit", [S.metric_unit(m, units) for m in summary["metric"]])
    t["summary"] = summary
    t["summary_shown"] = _shown_summary(summary.drop(columns=["unit"]), units)
    t["failures"] = S.failure_summary(df)
    t["failed_runs"] = S.failed_runs(df, facs)

    step("sensitivities in physical units")
    sl = S.slopes(df, facs, mets, sweep.design, confidence, shown=shown, units=units, spans=spans)

    # competition points
    t["scoring"], t["points"], t["points_top"] = pd.DataFrame(), pd.DataFrame(), pd.DataFrame()
    pts_df = None
    if sc is not None:
        step("competition points")
        pts = SC.points_table(df, facs, sc)
        t["scoring"] = sc.describe()
        t["points"] = pts
        pts_df = _points_frame(df, facs, pts, sc)
        pcols = ["points_total"] + [f"points_{e}" for e in sc.scored]
        top = pts.head(top_n).copy()
        top["replay"] = [f"ti-vehsim replay {label} --run {int(r)}" if pd.notna(r) else ""
                         for r in pts_df.set_index("point")["run_id"].reindex(top["point"])]
        t["points_top"] = top
        psl = S.slopes(pts_df, facs, pcols, sweep.design, confidence,
                       shown={POINTS_SCENE: [c for c in pcols if pts_df[c].nunique() > 1]}, spans=spans)
        sl = pd.concat([psl, sl], ignore_index=True)
        notes += sc.notes
        if (pts["n_dnf"] > 0).any():
            notes.append(f"{int((pts['n_dnf'] > 0).sum())} design point(s) have runs that did not finish; "
                         "those events score 0 points there (FSAE endurance: a point per completed lap).")
    t["slopes"] = sl
    t["decision"] = _decision(sl, {**head, POINTS_SCENE: "points_total"})
    nci = sl[sl["ci_low"].isna()]
    if len(nci):
        notes.append(f"{len(nci)} slope(s) have no confidence interval: the fit has as many unknowns as "
                     "runs (two levels, one run each); add a level or replicates (replicates: {n: 3, "
                     "random_road: true}) for one.")

    step("main effects and interactions")
    me = S.main_effects(df, facs, mets, sweep.factor_info, confidence=confidence, shown=shown)
    me.insert(3, "unit", [S.metric_unit(m, units) for m in me["metric"]])
    t["main_effects"] = me
    head_only = {s: [m] for s, m in head.items()}
    t["sensitivity"] = S.sensitivity(df, facs, mets, sweep.design, confidence=confidence, seed=seed, shown=shown)
    pairs, cells = S.interactions(df, facs, mets, ranking=t["sensitivity"], factor_info=sweep.factor_info,
                                  shown=head_only)
    pairs.insert(5, "ss_unit", [_squared(S.metric_unit(m, units)) for m in pairs["metric"]])
    cells.insert(2, "unit", [S.metric_unit(m, units) for m in cells["metric"]])
    t["interaction_pairs"], t["interaction_cells"] = pairs, cells

    step("comparisons")
    cmp = []
    many = []
    for f in facs:
        info = sweep.factor_info.get(f, {})
        levels = df[f].dropna().unique()
        numeric = S._is_numeric(df[f])
        discrete = info.get("kind") == "discrete" or (info.get("kind") is None and not numeric)
        if not discrete or len(levels) < 2:
            continue
        if numeric and len(levels) > _MAX_LEVELS_COMPARED:
            many.append(f)
            continue
        cmp.append(S.compare_factor_levels(df, f, mets, baseline=info.get("baseline"), factors=facs,
                                           lower_is_better=lower_is_better, max_variants=_MAX_VARIANTS,
                                           units=units, confidence=confidence, seed=seed))
    if compare is not None:
        mets2 = [m for m in mets if m in compare.results.columns]
        cmp.append(S.compare_sweeps(df, compare.results, mets2, baseline_label=sweep.name,
                                    variant_label=_other_label(sweep, compare),
                                    lower_is_better=lower_is_better, units=units,
                                    confidence=confidence, seed=seed))
    cmp = [c for c in cmp if len(c)]
    c = pd.concat(cmp, ignore_index=True) if cmp else pd.DataFrame(columns=S._CMP_COLS)
    c = _rows(c, [m in (shown.get(s) or ()) for s, m in zip(c["scene"], c["metric"])])
    c.insert(6, "unit", [S.metric_unit(m, units) for m in c["metric"]])
    t["comparisons"] = c
    if many:
        notes.append("Not compared level by level (their slopes are in the sensitivity table): "
                     + ", ".join(f"{f} ({df[f].nunique()} levels)" for f in many) + ".")
    single = c[c["diff"].notna() & c["p_value"].isna()]
    if len(single):
        notes.append(f"{len(single)} comparison(s) rest on one ok run per side: their difference is exact "
                     "for this deterministic simulator but has no confidence interval; replicates with "
                     "random roads (replicates: {n: 5, random_road: true}) give one.")

    step("best designs")
    directional = [m for m in mets if S.direction(m, lower_is_better)]
    best = S.best_designs(df, facs, directional, n=min(top_n, 5), lower_is_better=lower_is_better,
                          results_dir=label)
    best = _rows(best, [m in (shown.get(s) or ()) for s, m in zip(best["scene"], best["metric"])])
    best.insert(2, "better", ["lower" if S.direction(m, lower_is_better) > 0 else "higher" for m in best["metric"]])
    t["best"] = best

    objs, src = _pareto_objectives(pareto, sweep, head, shown, lower_is_better, sc, pts_df)
    t["pareto"], t["pareto_objectives"] = pd.DataFrame(), pd.DataFrame(columns=["scene", "metric", "better"])
    if objs is not None:
        t["pareto"] = S.pareto_front(src, facs, objs[0], objs[1], lower_is_better, results_dir=label)
        t["pareto_objectives"] = pd.DataFrame(
            [(s, m, {1: "lower", -1: "higher", 0: "lower"}[S.direction(m, lower_is_better)]) for s, m in objs],
            columns=["scene", "metric", "better"])

    thesis = []
    for f in THESIS_FACTORS:
        if f in facs and THESIS_METRIC in mets:
            thesis.append(S.main_effects(df, [f], [THESIS_METRIC], sweep.factor_info, n_bins=12, max_levels=50,
                                         confidence=confidence, shown=shown))
    th = pd.concat(thesis, ignore_index=True) if thesis else pd.DataFrame()
    if len(th):  # the thesis measured the time over a distance on the acceleration event
        accel = [s for s in th["scene"].unique() if "accel" in s.lower()]
        th = th[th["scene"].isin(accel)].reset_index(drop=True)
    t["thesis"] = th
    t["notes"] = pd.DataFrame({"note": notes})
    return t


def _pareto_objectives(pareto, sweep, head, shown, lower_is_better, sc, pts_df):
    """The two objectives of the Pareto front and the table they are read from: given, else
    total points against a mass factor (scored sweeps), else the headline metrics of the first
    two scenes (acceleration time against skidpad time), else a scene's two first ranked metrics."""
    df = sweep.results
    if pareto:
        objs = [tuple(o) for o in pareto][:2]
        src = pts_df if pts_df is not None and any(s == POINTS_SCENE for s, _ in objs) else df
        return (objs, src) if len(objs) == 2 else (None, None)
    if sc is not None and pts_df is not None:
        mass = [f for f in sweep.factors if ".mass." in f and S._is_numeric(df[f])]
        if mass:
            return [(POINTS_SCENE, "points_total"), (POINTS_SCENE, mass[0])], pts_df
        scored = [c for c in pts_df.columns if c.startswith("points_") and c != "points_total"]
        if len(scored) >= 2:
            return [(POINTS_SCENE, scored[0]), (POINTS_SCENE, scored[1])], pts_df
    pairs = [(s, m) for s, m in head.items() if S.direction(m, lower_is_better)]
    if len(pairs) >= 2:
        return pairs[:2], df
    for s, mets in shown.items():
        d = [m for m in mets if S.direction(m, lower_is_better)]
        if len(d) >= 2:
            return [(s, d[0]), (s, d[1])], df
    return None, None


def _other_label(a: S.Sweep, b: S.Sweep) -> str:
    return b.name if b.name != a.name else f"{b.name} ({b.path.name})"


# --------------------------------------------------------------------------------------------
# figures (each drawn once; Agg canvas, fixed margins: constrained layout costs as much as the
# drawing)
# --------------------------------------------------------------------------------------------
def _figure(w: float, h: float, rows: int = 1, cols: int = 1, sharey: bool | str = False, **adjust):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=_DPI)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False, sharey=sharey)).ravel()
    pad = {"left": 0.08, "right": 0.98, "bottom": 0.1, "top": 0.9, "wspace": 0.3, "hspace": 0.55}
    pad.update(adjust)
    fig.subplots_adjust(**pad)
    return fig, axes


def _png(fig) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(fig, alt: str) -> str:
    return f'<img class="plot" alt="{html.escape(alt)}" src="data:image/png;base64,{_png(fig)}">'


def _all_numeric(s: pd.Series) -> bool:
    """True when every value is a real number (level columns mix numbers and labels)."""
    return bool(len(s)) and all(isinstance(v, (int, float, np.integer, np.floating))
                                and not isinstance(v, bool) for v in s)


def _small(ax, n: int = 4) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.tick_params(labelsize=7)
    ax.xaxis.set_major_locator(MaxNLocator(n))
    ax.yaxis.set_major_locator(MaxNLocator(n))


def _fig_decision(dec: pd.DataFrame) -> object:
    """One panel per scene (headline metric) and for points: change per factor step, with CI."""
    groups = list(dec.groupby(["scene", "metric"], sort=False))
    n = len(groups)
    cols = min(2, n)
    rows = int(np.ceil(n / cols))
    nf = max(len(g) for _, g in groups)
    h = (0.32 * nf + 1.2) * rows + 0.4
    fig, axes = _figure(11, h, rows, cols, left=0.2, right=0.98, wspace=0.9, hspace=0.9 / (0.32 * nf + 1.2) + 0.3,
                        bottom=0.6 / h, top=1 - 0.6 / h)
    for ax, ((scene, metric), g) in zip(axes, groups):
        y = np.arange(len(g))[::-1]
        e = g["change"].to_numpy(dtype=float)
        lo, hi = g["ci_low"].to_numpy(dtype=float), g["ci_high"].to_numpy(dtype=float)
        err = np.nan_to_num(np.vstack([e - lo, hi - e]))
        sign = S.direction(metric)
        colour = np.where(e * sign < 0, "#54a24b", "#e45756") if sign else np.full(len(e), "#7f7f7f")
        ax.barh(y, e, xerr=err, color=colour, capsize=2, height=0.6)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(y, [f"{_short(f)} ({p if ' vs ' in p else '+' + p})" for f, p in zip(g["factor"], g["per"])],
                      fontsize=7)
        u = g["unit"].iloc[0]
        ax.set_xlabel(f"change of {metric}" + (f" ({u})" if u not in ("", "-") else ""), fontsize=8)
        ax.set_title(f"{scene}: {metric}", fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle("what one step of each factor changes (95% CI); green better, red worse, grey neither",
                 fontsize=9)
    return fig


def _fig_distributions(df: pd.DataFrame, pairs: list[tuple[str, str]], summary: pd.DataFrame, units) -> object:
    """One histogram per (scene, metric) pair, with the mean, median, p5 and p95 marked."""
    pairs = pairs[:_MAX_HIST]
    cols = min(4, len(pairs))
    rows = int(np.ceil(len(pairs) / cols))
    h = 2.3 * rows + 0.5
    fig, axes = _figure(11, h, rows, cols, left=0.06, bottom=0.5 / h + 0.06 / rows, top=1 - 0.45 / h)
    srow = summary.set_index(["scene", "metric"])
    for ax, (scene, m) in zip(axes, pairs):
        u, scale = S.shown_unit(m, units)
        g = S.ok_runs(df[df["scene"] == scene])
        v = pd.to_numeric(g[m], errors="coerce").to_numpy(dtype=float)
        v = v[np.isfinite(v)] * scale
        ax.hist(v, bins=min(40, max(5, int(np.sqrt(len(v))))), color="#4c78a8", alpha=0.85)
        if (scene, m) in srow.index:
            r = srow.loc[(scene, m)]
            for key, c, ls in (("mean", "#d62728", "-"), ("median", "#2ca02c", "--"), ("p5", "#7f7f7f", ":"),
                               ("p95", "#7f7f7f", ":")):
                ax.axvline(float(r[key]) * scale, color=c, ls=ls, lw=1.0)
        ax.set_xlabel(S.axis_label(m, units), fontsize=8)
        ax.set_ylabel("runs", fontsize=7)
        ax.set_title(scene, fontsize=8)
        _small(ax)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    fig.suptitle("distributions of ok runs (red mean, green median, grey p5 / p95)", fontsize=9)
    return fig


def _fig_main_effects(me: pd.DataFrame, pairs: list[tuple[str, str]], facs: list[str], units) -> object:
    """Rows: (scene, metric) pairs; columns: factors."""
    rows, cols = len(pairs), len(facs)
    h = 2.0 * rows + 0.5
    fig, axes = _figure(min(11, 2.4 * cols + 1.2), h, rows, cols, left=0.13, bottom=0.5 / h + 0.05 / rows,
                        top=1 - 0.4 / h, wspace=0.08, sharey="row")
    axes = axes.reshape(rows, cols)
    for i, (scene, m) in enumerate(pairs):
        u, scale = S.shown_unit(m, units)
        for j, f in enumerate(facs):
            ax = axes[i, j]
            d = me[(me["scene"] == scene) & (me["metric"] == m) & (me["factor"] == f)]
            if d.empty:
                ax.set_visible(False)
                continue
            mean = d["mean"].to_numpy(dtype=float) * scale
            lo, hi = d["ci_lo"].to_numpy(dtype=float) * scale, d["ci_hi"].to_numpy(dtype=float) * scale
            if _all_numeric(d["x"]):
                x = d["x"].to_numpy(dtype=float)
                ax.plot(x, mean, "o-", color="#1f77b4", ms=3)
                ax.fill_between(x, lo, hi, color="#1f77b4", alpha=0.25, lw=0)
            else:
                x = np.arange(len(d))
                ax.errorbar(x, mean, yerr=np.nan_to_num(np.vstack([mean - lo, hi - mean])), fmt="o",
                            color="#1f77b4", ms=4, capsize=3)
                ax.set_xticks(x, d["level"], fontsize=7)
            fu = S.factor_unit(f)
            ax.set_xlabel(_short(f) + (f" ({fu})" if fu not in ("", "-") else ""), fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{scene}:\n" + S.axis_label(m, units), fontsize=8)
            _small(ax)
    fig.suptitle("main effects (mean per level or quantile bin, 95% CI band)", fontsize=9)
    return fig


def _fig_interactions(pairs: pd.DataFrame, cells: pd.DataFrame, units) -> object:
    """One panel per pair (a scene's strongest first): cell means of factor a per level of b."""
    n = len(pairs)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    h = 2.9 * rows + 0.5
    fig, axes = _figure(min(11, 2.9 * cols + 0.6), h, rows, cols, left=0.09 if cols > 1 else 0.2,
                        bottom=0.5 / h + 0.05 / rows, top=1 - 0.55 / h, wspace=0.45, hspace=0.7)
    for ax, (_, p) in zip(axes, pairs.iterrows()):
        scene, metric = p["scene"], p["metric"]
        u, scale = S.shown_unit(metric, units)
        c = cells[(cells["scene"] == scene) & (cells["metric"] == metric) & (cells["factor_a"] == p["factor_a"])
                  & (cells["factor_b"] == p["factor_b"])]
        numeric = _all_numeric(c["x_a"])
        lv_a = list(dict.fromkeys(c["level_a"]))
        for lb, hh in c.groupby("level_b", sort=False):
            x = hh["x_a"].to_numpy(dtype=float) if numeric else [lv_a.index(v) for v in hh["level_a"]]
            ax.plot(x, hh["mean"].to_numpy(dtype=float) * scale, "o-", ms=3, label=f"{lb}")
        if not numeric:
            ax.set_xticks(range(len(lv_a)), lv_a, fontsize=7)
        fu = S.factor_unit(p["factor_a"])
        ax.set_xlabel(_short(p["factor_a"]) + (f" ({fu})" if fu not in ("", "-") else ""), fontsize=8)
        ax.set_ylabel(S.axis_label(metric, units), fontsize=7)
        ax.set_title(f"{scene}\n× {_short(p['factor_b'])}: {S.fmt_num(100 * p['interaction_share'], 3)}% of variance",
                     fontsize=7)
        ax.legend(title=_short(p["factor_b"]), fontsize=6, title_fontsize=6, loc="upper right")
        _small(ax)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle("strongest two-factor interaction per scene (cell means)", fontsize=9)
    return fig


def _fig_sensitivity(sens: pd.DataFrame, head: Mapping[str, str]) -> object:
    groups = [(s, m, g) for (s, m), g in sens.groupby(["scene", "metric"], sort=False) if head.get(s) == m]
    n = len(groups)
    cols = min(2, n)
    rows = int(np.ceil(n / cols))
    nf = max(len(g) for *_, g in groups)
    h = (0.4 * nf + 1.2) * rows + 0.3
    fig, axes = _figure(11, h, rows, cols, left=0.2, wspace=0.9, bottom=0.55 / h, top=1 - 0.6 / h,
                        hspace=0.8)
    for ax, (scene, metric, s) in zip(axes, groups):
        s = s.sort_values("rank", ascending=False)
        y = np.arange(len(s))
        if (s["method"] == "sobol").all():
            ax.barh(y + 0.2, s["ST"], 0.38, xerr=s["ST_conf"], color="#e45756", label="total ST", capsize=2)
            ax.barh(y - 0.2, s["S1"], 0.38, xerr=s["S1_conf"], color="#4c78a8", label="first-order S1", capsize=2)
            ax.set_xlabel("Sobol index (95% bootstrap CI)", fontsize=8)
        else:
            err = np.nan_to_num(np.vstack([s["src"] - s["src_lo"], s["src_hi"] - s["src"]]))
            ax.barh(y + 0.2, s["src"], 0.38, xerr=err, color="#4c78a8", label="SRC", capsize=2)
            ax.barh(y - 0.2, s["spearman"], 0.38, color="#f58518", label="Spearman ρ")
            ax.axvline(0, color="k", lw=0.8)
            ax.set_xlabel("standardised coefficient (95% CI) / rank correlation (-)", fontsize=8)
        ax.set_yticks(y, [_short(f) for f in s["factor"]], fontsize=7)
        ax.legend(fontsize=6, loc="lower right")
        ax.set_title(f"{scene}: {metric}", fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle("what matters most (share of the variation; dimensionless)", fontsize=9)
    return fig


def _fig_pareto(p: pd.DataFrame, objs: pd.DataFrame, units) -> object:
    fig, (ax,) = _figure(6, 4.4, left=0.14, bottom=0.13, top=0.9)
    (sa, ma, ba), (sb, mb, bb) = objs[["scene", "metric", "better"]].itertuples(index=False)
    ca, cb = f"{sa}:{ma}", f"{sb}:{mb}"
    ua, ka = _axis_of(ma, units)
    ub, kb = _axis_of(mb, units)
    off, on = p[~p["on_front"]], p[p["on_front"]].sort_values(ca)
    ax.scatter(off[ca] * ka, off[cb] * kb, s=6, color="#bbbbbb", label="design points", rasterized=True)
    ax.plot(on[ca] * ka, on[cb] * kb, "o-", color="#d62728", ms=4, label=f"Pareto front ({len(on)})")
    ax.set_xlabel(f"{sa}: {_short(ma)}" + (f" ({ua})" if ua not in ("", "-") else "") + f", {ba} is better",
                  fontsize=8)
    ax.set_ylabel(f"{sb}: {_short(mb)}" + (f" ({ub})" if ub not in ("", "-") else "") + f", {bb} is better",
                  fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    _small(ax, 6)
    ax.set_title("Pareto front (mean over replicates)", fontsize=9)
    return fig


def _si_unit(name: str) -> str:
    """SI unit of a Pareto objective: a metric, points, or a factor."""
    if name in S.registry.METRICS or name.startswith("points_"):
        return S.metric_unit(name)
    return S.factor_unit(name)


def _axis_of(name: str, units) -> tuple[str, float]:
    """Unit and scale of a Pareto objective: a metric, points, or a factor (its own unit)."""
    if name in S.registry.METRICS or name.startswith("points_"):
        return S.shown_unit(name, units)
    return S.factor_unit(name), 1.0


def _fig_points(top: pd.DataFrame, scored: list[str]) -> object:
    fig, (ax,) = _figure(9, 0.32 * len(top) + 1.3, left=0.12, bottom=0.55 / (0.32 * len(top) + 1.3) + 0.05,
                         top=1 - 0.35 / (0.32 * len(top) + 1.3))
    y = np.arange(len(top))[::-1]
    left = np.zeros(len(top))
    colours = ["#4c78a8", "#f58518", "#54a24b", "#e45756", "#72b7b2"]
    for e, c in zip(scored, colours):
        v = top[f"points_{e}"].to_numpy(dtype=float)
        ax.barh(y, v, left=left, color=c, label=e, height=0.7)
        left += v
    ax.set_yticks(y, [f"#{r} point {p}" for r, p in zip(top["rank"], top["point"])], fontsize=7)
    ax.set_xlabel("points", fontsize=8)
    ax.legend(fontsize=7, ncol=len(scored), loc="lower left")
    ax.tick_params(axis="x", labelsize=7)
    ax.set_title("best design points: points per event", fontsize=9)
    return fig


def _fig_points_vs_factors(pts: pd.DataFrame, facs: list[str], psl: pd.DataFrame) -> object:
    facs = [f for f in facs if S._is_numeric(pts[f]) and pts[f].nunique() > 1][:_MAX_FACTORS]
    cols = min(3, len(facs))
    rows = int(np.ceil(len(facs) / cols))
    fig, axes = _figure(11, 2.7 * rows + 0.4, rows, cols, left=0.07, bottom=0.5 / (2.7 * rows + 0.4) + 0.05 / rows,
                        top=1 - 0.35 / (2.7 * rows + 0.4))
    y = pts["points_total"].to_numpy(dtype=float)
    for ax, f in zip(axes, facs):
        x = pts[f].to_numpy(dtype=float)
        ax.plot(x, y, ".", ms=3, color="#4c78a8", alpha=0.6, rasterized=True)
        r = psl[(psl["metric"] == "points_total") & (psl["factor"] == f)]
        if len(r):
            xs = np.array([x.min(), x.max()])
            b = float(r["slope"].iloc[0])
            ax.plot(xs, y.mean() + b * (xs - x.mean()), "-", color="#d62728", lw=1.2,
                    label=f"{S.fmt_num(b * r['per'].iloc[0], 3)} points per {r['per_label'].iloc[0]}")
            ax.legend(fontsize=7, loc="upper right")
        fu = S.factor_unit(f)
        ax.set_xlabel(_short(f) + (f" ({fu})" if fu not in ("", "-") else ""), fontsize=8)
        ax.set_ylabel("total points", fontsize=8)
        _small(ax)
    for ax in axes[len(facs):]:
        ax.set_visible(False)
    fig.suptitle("total points per design point against each factor (red: slope holding the others)", fontsize=9)
    return fig


def _fig_thesis(m: pd.DataFrame, title: str, xlabel: str, ylabel: str, scene: str) -> object:
    fig, (ax,) = _figure(5.5, 3.8, left=0.14, bottom=0.14, top=0.9)
    x = m["x"].to_numpy(dtype=float)
    lo = m["mean"] - m["ci_lo"]
    hi = m["ci_hi"] - m["mean"]
    ax.errorbar(x, m["mean"], yerr=np.vstack([lo.fillna(0), hi.fillna(0)]), fmt="o-", capsize=3,
                color="#1f77b4", label="mean, 95% CI")
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.set_title(f"{title} ({scene})", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.tick_params(labelsize=7)
    return fig


def _fig_forest(c: pd.DataFrame, units) -> object:
    groups = list(c.groupby("metric", sort=False))[:_MAX_FOREST]
    heights = [0.3 * len(g) + 0.8 for _, g in groups]
    total = sum(heights) + 0.3
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, total), dpi=_DPI)
    axes = fig.subplots(len(groups), 1, squeeze=False, gridspec_kw={"height_ratios": heights}).ravel()
    fig.subplots_adjust(left=0.38, right=0.97, bottom=0.45 / total, top=1 - 0.15 / total, hspace=0.9)
    for ax, (metric, cm) in zip(axes, groups):
        y = np.arange(len(cm))[::-1]
        err = np.vstack([(cm["diff"] - cm["ci_lo"]).fillna(0), (cm["ci_hi"] - cm["diff"]).fillna(0)])
        sig = cm["significant"].to_numpy(dtype=bool)
        for mask, col in ((sig, "#d62728"), (~sig, "#7f7f7f")):
            if mask.any():
                ax.errorbar(cm["diff"].to_numpy()[mask], y[mask], xerr=err[:, mask], fmt="o", ms=4,
                            color=col, ecolor=col, capsize=3)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(y, [f"{v} vs {b} · {s}" for v, b, s in zip(cm["variant"], cm["baseline"], cm["scene"])],
                      fontsize=7)
        u = S.metric_unit(metric, units)
        ax.set_xlabel(f"{metric}: variant − baseline" + (f" ({u})" if u not in ("", "-") else "")
                      + ", 95% bootstrap CI; red = significant", fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
    return fig


# --------------------------------------------------------------------------------------------
# HTML helpers
# --------------------------------------------------------------------------------------------
def _cell(v) -> str:
    if isinstance(v, str):
        if v.startswith("ti-vehsim "):
            return f"<code>{html.escape(v)}</code>"
        return html.escape(v)
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "–"
    return html.escape(S.fmt_num(v))


def _table(df: pd.DataFrame, cls: str = "", max_rows: int | None = None) -> str:
    if df is None or len(df) == 0:
        return "<p class='muted'>none</p>"
    note = ""
    if max_rows is not None and len(df) > max_rows:
        note = f"<p class='muted'>showing the first {max_rows} of {len(df)} rows</p>"
        df = df.head(max_rows)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>"
                   for row in df.itertuples(index=False))
    return f"{note}<table class='{cls}'><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _scroll(df: pd.DataFrame, max_rows: int | None = None) -> str:
    return "<div class='scroll'>" + _table(df, max_rows=max_rows) + "</div>"


def _details(summary: str, body: str) -> str:
    return f"<details><summary>{html.escape(summary)}</summary>{body}</details>"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0 auto;max-width:1200px;
padding:1em 2em;color:#222;line-height:1.4}
h1{border-bottom:3px solid #4c78a8;padding-bottom:.2em}h2{border-bottom:1px solid #ccc;margin-top:2em}
h3{margin-top:1.4em;color:#345}
table{border-collapse:collapse;margin:.5em 0 1em;font-size:.82em}
th,td{border:1px solid #ddd;padding:3px 7px;text-align:right}th{background:#f0f4f8}
td:first-child,th:first-child{text-align:left}tbody tr:nth-child(even){background:#fafafa}
code{background:#f4f4f4;padding:1px 4px;border-radius:3px;font-size:.95em;white-space:nowrap}
img.plot{max-width:100%;display:block;margin:.5em 0}
.muted{color:#777;font-size:.9em}.verdict{margin:.2em 0}.sig{color:#b22}
nav a{margin-right:1em}.kv td{text-align:left}.fail{color:#b22;font-weight:bold}
.scroll{overflow-x:auto}.lede{font-size:1.05em}.notes li{margin:.2em 0}
h2.details{color:#555;border-bottom-style:dashed}
"""


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------
@dataclass
class Report:
    """What :func:`make_report` wrote: the HTML path, the tables behind it and the sweep."""

    path: Path
    tables: dict[str, pd.DataFrame]
    sweep: S.Sweep


def build_report(results_dir, metrics: Sequence[str] | None = None, compare_dir=None, out=None, **kw) -> Path:
    """Write a self-contained HTML report of the sweep in ``results_dir``; return its path
    (:func:`make_report` has the keywords)."""
    return make_report(results_dir, metrics, compare_dir, out, **kw).path


def make_report(results_dir, metrics: Sequence[str] | None = None, compare_dir=None, out=None, *,
                lower_is_better: Mapping | None = None, units: Mapping | None = None,
                top_n: int = 10, pareto: Sequence[tuple[str, str]] | None = None,
                confidence: float = 0.95, seed: int = 0, scoring=None,
                progress: bool | None = None, laps: bool = False) -> Report:
    """Write a self-contained HTML report of the sweep in ``results_dir``.

    ``metrics``: metric columns to report (default: the manifest's).  ``compare_dir``: a second
    sweep; the sweep in ``results_dir`` is the baseline and differences are
    ``compare_dir - results_dir``.  ``out``: the HTML path (default ``results_dir/report.html``;
    a directory means ``out/report.html``); ``summary.md``, ``summary.csv``,
    ``sensitivity.csv`` and (scored sweeps) ``points.csv`` are written next to it.
    ``pareto``: two (scene, metric) objectives (default: total points against a mass factor,
    else the first two scenes' headline metrics); the scene ``"points"`` names the points table.
    ``lower_is_better``: ``{metric: bool}`` overriding the metric registry's directions.
    ``scoring``: a ``scoring:`` block (mapping) replacing the sweep's own.  ``progress``: a line
    per stage on stderr (default: when stderr is a terminal).  ``laps``: simulate each scene's
    reference and best run again with traces and add the lap-sim plots and ``laps.csv``
    (:mod:`ti_vehsim.report.laps`; costs a kernel compile).
    """
    prog = _Progress(sys.stderr.isatty() if progress is None else bool(progress), 12 if laps else 11)
    prog("reading results")
    sweep = S.load_sweep(results_dir, metrics)
    compare = S.load_sweep(compare_dir, sweep.metrics) if compare_dir is not None else None
    out = Path(out) if out is not None else Path(results_dir) / "report.html"
    if out.is_dir() or (out.suffix.lower() not in (".html", ".htm") and not out.exists()):
        out = out / "report.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    label = str(results_dir)
    t = compute_tables(sweep, compare, lower_is_better=lower_is_better, units=units, top_n=top_n,
                       pareto=pareto, confidence=confidence, seed=seed, results_label=label,
                       scoring=scoring, progress=prog)
    prog("figures")
    head = dict(zip(t["headline"]["scene"], t["headline"]["metric"]))
    scored = len(t["points"]) > 0
    body: list[str] = []
    toc = [("decision", "What each factor is worth")]
    if scored:
        toc.append(("points", "Competition points"))
    toc.append(("best", "Best designs"))
    if laps:
        toc.append(("laps", "Laps"))
    toc += [("overview", "Overview"), ("distributions", "Distributions"),
            ("effects", "Main effects & interactions"), ("sensitivity", "Sensitivity indices"),
            ("comparisons", "Comparisons")]
    if len(t["thesis"]):
        toc.append(("thesis", "Thesis figures"))
    toc.append(("notes", "Notes"))
    body.append(f"<h1>Sweep report: {html.escape(sweep.name)}</h1>")
    body.append(_lede(sweep, t))
    body.append("<nav>" + "".join(f"<a href='#{a}'>{html.escape(n)}</a>" for a, n in toc) + "</nav>")
    body += _decision_section(t, units)
    if scored:
        prog("points figures")
        body += _points_section(t, sweep)
    body += _best(t, units)
    lap_table = None
    if laps:
        from .laps import laps_section

        prog("lap plots (simulating the reference and best runs)")
        parts, lap_table = laps_section(Path(results_dir), sweep, t, head, _img, _scroll)
        body += parts
    body += _overview(sweep, compare, t)
    prog("distribution figures")
    body += _distributions(sweep, t, head, units)
    prog("main-effect figures")
    body += _effects(sweep, t, head, units)
    body += _sensitivity(t, head)
    body += _comparisons(t, compare is not None, sweep, compare, units)
    if len(t["thesis"]):
        body += _thesis(sweep, t)
    body += _notes(t)
    gen = _dt.datetime.now().isoformat(timespec="seconds")
    from .. import __version__
    body.append(f"<p class='muted'>generated by ti_vehsim {html.escape(__version__)} on {gen}</p>")
    doc = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
           f"<title>Sweep report: {html.escape(sweep.name)}</title><style>{_CSS}</style></head>"
           "<body>" + "\n".join(body) + "</body></html>")
    prog("writing files")
    out.write_text(doc, encoding="utf-8")
    t["summary"].to_csv(out.parent / "summary.csv", index=False)
    t["slopes"].to_csv(out.parent / "sensitivity.csv", index=False)
    if scored:
        t["points"].to_csv(out.parent / "points.csv", index=False)
    if lap_table is not None and len(lap_table):
        lap_table.to_csv(out.parent / "laps.csv", index=False)
    (out.parent / "summary.md").write_text(_markdown(sweep, compare, t), encoding="utf-8")
    prog.done(out)
    return Report(out, t, sweep)


def _lede(sweep: S.Sweep, t) -> str:
    df = sweep.results
    n_fail = int((df["status"] != "ok").sum())
    n_pts = df["point"].nunique() if "point" in df.columns else len(df)
    d = sweep.design.get("method", "unknown design")
    facs = ", ".join(f"{_short(f)} ({S.factor_unit(f) or '–'})" for f in sweep.factors) or "none"
    text = (f"{len(df)} runs: {n_pts} design points ({html.escape(str(d))}) on {len(sweep.scenes)} scene(s), "
            f"{n_fail} failed. Factors: {html.escape(facs)}.")
    if len(t["points_top"]):
        b = t["points_top"].iloc[0]
        text += (f" Best design point: {int(b['point'])} with {S.fmt_num(b['points_total'])} points "
                 f"of {S.fmt_num(t['scoring']['max points'].sum())}.")
    return f"<p class='lede'>{text}</p>"


def _decision_section(t, units) -> list[str]:
    dec, sl = t["decision"], t["slopes"]
    out = ["<h2 id='decision'>What each factor is worth</h2>",
           "<p class='muted'>Change of each scene's headline metric (and of the total points) for one "
           "step of each factor, from a least-squares fit of the metric on all factors the design "
           "varies (one factor at a time for a one-at-a-time design); 95% t interval from the scatter "
           "about the fit (nonlinearity, interactions, replicate noise). All slopes, in SI units per "
           "factor unit: <code>sensitivity.csv</code>.</p>"]
    if len(dec) == 0:
        out.append("<p class='muted'>No numeric factor varies: nothing to fit.</p>")
        return out
    out.append(_img(_fig_decision(dec), "what each factor is worth"))
    out.append(_scroll(dec))
    rest = sl.drop(columns=["per", "note"])
    out.append(_details(f"every metric ({len(sl)} slopes)", _scroll(rest)))
    return out


def _points_section(t, sweep) -> list[str]:
    sc, top, pts = t["scoring"], t["points_top"], t["points"]
    scored = [c[len("points_"):] for c in pts.columns if c.startswith("points_") and c != "points_total"]
    out = ["<h2 id='points'>Competition points</h2>",
           "<p class='muted'>Points per design point against the field's best times (reference); a run "
           "that did not finish scores 0. Full table: <code>points.csv</code>.</p>",
           _scroll(sc)]
    out.append(_img(_fig_points(top, scored), "points per event of the best design points"))
    out.append(_scroll(top))
    psl = t["slopes"][t["slopes"]["scene"] == POINTS_SCENE]
    out.append("<h3>Points per unit of each factor</h3>")
    if len(psl):
        out.append(_img(_fig_points_vs_factors(pts, sweep.factors, psl), "points against each factor"))
        out.append(_scroll(psl[["metric", "factor", "unit", "slope", "ci_low", "ci_high", "per_label", "effect",
                                "effect_low", "effect_high", "n", "method"]]))
    else:
        out.append("<p class='muted'>The points do not vary over this design.</p>")
    return out


def _best(t, units) -> list[str]:
    b, p = t["best"], t["pareto"]
    head = dict(zip(t["headline"]["scene"], t["headline"]["metric"]))
    out = ["<h2 id='best'>Best designs</h2>",
           "<p class='muted'>Design points ranked by the mean over ok replicates, in each metric's "
           "better direction (points with a failed run excluded). Replay a row in the viewer with its "
           "command.</p>"]
    if len(p):
        objs = t["pareto_objectives"]
        ca, cb = [f"{s}:{m}" for s, m in objs[["scene", "metric"]].itertuples(index=False)]
        out.append(f"<h3>Pareto front: {html.escape(ca)} vs {html.escape(cb)}</h3>")
        out.append(_img(_fig_pareto(p, objs, units), "Pareto front"))
        out.append("<p class='muted'>Table in SI units: " + "; ".join(
            f"{html.escape(f'{s}:{m}')} in {html.escape(_si_unit(m) or '–')}, {html.escape(b)} is better"
            for s, m, b in objs[["scene", "metric", "better"]].itertuples(index=False)) + ".</p>")
        out.append(_scroll(p[p["on_front"]].drop(columns=["on_front"]), max_rows=50))
    others = []
    for (scene, metric), g in b.groupby(["scene", "metric"], sort=False):
        block = (f"<h3>{html.escape(scene)} · {html.escape(metric)} ({html.escape(S.metric_unit(metric, units) or '–')}, "
                 f"{html.escape(g['better'].iloc[0])} is better)</h3>"
                 + _scroll(g.drop(columns=["scene", "metric", "better"])))
        (out if head.get(scene) == metric else others).append(block)
    if others:
        out.append(_details(f"best designs on the other metrics ({len(others)})", "".join(others)))
    return out


def _overview(sweep: S.Sweep, compare: S.Sweep | None, t) -> list[str]:
    m, df = sweep.manifest, sweep.results
    n_fail = int((df["status"] != "ok").sum())
    design = sweep.design
    kv = [("sweep", sweep.name), ("sweep file", m.get("sweep_file", "")),
          ("results", str(sweep.path)), ("scenes", ", ".join(sweep.scenes)),
          ("design", ", ".join(f"{k}={v}" for k, v in design.items()) or "unknown"),
          ("runs in table", len(df))]
    if m.get("n_runs") is not None and int(m["n_runs"]) != len(df):
        kv.append(("runs planned (manifest)", int(m["n_runs"])))
    kv += [("failed runs", n_fail), ("metrics", ", ".join(sweep.metrics)),
           ("wall time (s)", m.get("wall_time_s")), ("started", m.get("started", "")),
           ("finished", m.get("finished", "")), ("version", m.get("version", "")),
           ("git revision", m.get("git_revision", "")), ("machine", m.get("machine", "")),
           ("arch", m.get("arch", ""))]
    if compare is not None:
        kv.append(("compared with", f"{compare.name} ({compare.path}), {len(compare.results)} runs"))
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td class='{'fail' if k == 'failed runs' and v else ''}'>"
                   f"{_cell(v if v is not None else '')}</td></tr>" for k, v in kv)
    out = ["<h2 id='overview' class='details'>Overview</h2>", f"<table class='kv'>{rows}</table>"]
    out += ["<h3>Factors</h3>", _table(t["factors"])]
    out += ["<h3>Run status</h3>", _table(t["failures"])]
    out += [f"<h3>Failed runs ({len(t['failed_runs'])})</h3>",
            _scroll(t["failed_runs"], max_rows=_MAX_FAILED_ROWS)]
    return out


def _distributions(sweep: S.Sweep, t, head, units) -> list[str]:
    out = ["<h2 id='distributions' class='details'>Distributions</h2>",
           "<p class='muted'>ok runs only; std with ddof=1; percentiles by linear interpolation; in the "
           "units people read (km/h, g, deg; SI in <code>summary.csv</code>). Histograms of each scene's "
           "headline metric.</p>",
           _scroll(t["summary_shown"])]
    if head:
        out.append(_img(_fig_distributions(sweep.results, list(head.items()), t["summary"], units),
                        "distributions of the headline metrics"))
    return out


def _effects(sweep: S.Sweep, t, head, units) -> list[str]:
    out = ["<h2 id='effects' class='details'>Main effects &amp; interactions</h2>",
           "<p class='muted'>Mean of ok runs per factor level (continuous factors in quantile bins) "
           "with the 95% t confidence interval of the mean, drawn for each scene's headline metric "
           "(every metric in the table). Interaction strength: share of the headline metric's variance "
           "explained by the two-factor interaction beyond both main effects (two-way ANOVA).</p>"]
    me = t["main_effects"]
    facs = [f for f in sweep.factors if f in set(me["factor"])][:_MAX_FACTORS]
    have = set(zip(me["scene"], me["metric"]))
    pairs = [(s, m) for s, m in head.items() if (s, m) in have]
    if pairs and facs:
        out.append(_img(_fig_main_effects(me, pairs, facs, units), "main effects on the headline metrics"))
    out.append(_details(f"main-effects table, every metric ({len(me)} rows)", _scroll(me)))
    pairs, cells = t["interaction_pairs"], t["interaction_cells"]
    if len(pairs):
        out.append(_img(_fig_interactions(pairs.groupby(["scene", "metric"], sort=False).head(1), cells, units),
                        "interactions"))
        out.append(_scroll(pairs))
        out.append(_details("interaction cell means", _scroll(cells)))
    return out


def _sensitivity(t, head) -> list[str]:
    sens = t["sensitivity"]
    out = ["<h2 id='sensitivity' class='details'>Sensitivity indices: what matters most</h2>",
           "<p class='muted'>Dimensionless shares of the variation, next to the slopes in units above: "
           "Sobol first-order (S1) and total (ST) indices with SALib bootstrap 95% CIs on Saltelli "
           "designs; otherwise standardised regression coefficients (OLS on z-scores, t CIs) and "
           "Spearman rank correlations.</p>"]
    if len(sens) == 0:
        return out + ["<p class='muted'>none</p>"]
    fallback = {n.split("; ")[0] for n in sens["note"].dropna() if n.startswith("Sobol not possible")}
    for n in sorted(fallback):
        out.append(f"<p class='muted'>{html.escape(n)}</p>")
    if any(head.get(s) == m for s, m in zip(sens["scene"], sens["metric"])):
        out.append(_img(_fig_sensitivity(sens, head), "sensitivity of the headline metrics"))
    sobol = (sens["method"] == "sobol").all()
    cols = (["scene", "metric", "factor", "rank", "S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi", "n"] if sobol else
            ["scene", "metric", "factor", "rank", "src", "src_lo", "src_hi", "spearman", "spearman_p", "r2", "n"])
    if sens["note"].fillna("").str.len().gt(0).any():
        cols.append("note")
    first = _rows(sens, [head.get(s) == m for s, m in zip(sens["scene"], sens["metric"])])
    out.append(_scroll(first[cols]))
    out.append(_details(f"every metric ({len(sens)} rows)", _scroll(sens[cols])))
    return out


def _comparisons(t, have_compare: bool, sweep, compare, units) -> list[str]:
    c = t["comparisons"]
    out = ["<h2 id='comparisons' class='details'>Comparisons</h2>",
           "<p class='muted'>Difference = variant − baseline; 95% percentile bootstrap CI of the "
           "mean difference; Welch's t-test, or the paired t-test (effect size d_z) when runs share "
           "random numbers (same seed per replicate). Significant at p&lt;0.05.</p>"]
    if have_compare:
        out.append(f"<p>Baseline sweep: <b>{html.escape(sweep.name)}</b>; variant sweep: "
                   f"<b>{html.escape(_other_label(sweep, compare))}</b>.</p>")
    if len(c) == 0:
        out.append("<p class='muted'>No discrete factor with few levels and no second sweep to compare.</p>")
        return out
    out.append("<ul>" + "".join(
        f"<li class='verdict{' sig' if s else ''}'>{html.escape(v)}</li>"
        for v, s in zip(c["verdict"], c["significant"])) + "</ul>")
    drawn = c[c["ci_lo"].notna()]
    if len(drawn):
        out.append(_img(_fig_forest(drawn, units), "comparison forest plot"))
    shown = c.drop(columns=["verdict", "kind", "factor", "paired", "better"])
    out.append(_scroll(shown))
    for f in sweep.factors:
        n_lv = sweep.results[f].nunique()
        if f in set(c["factor"]) and n_lv - 1 > (c["factor"] == f).groupby(
                [c["scene"], c["metric"]]).sum().max():
            out.append(f"<p class='muted'>{html.escape(f)}: only the first "
                       f"{_MAX_VARIANTS} of {n_lv - 1} variant levels are compared.</p>")
    return out


def _thesis(sweep, t) -> list[str]:
    th = t["thesis"]
    out = ["<h2 id='thesis' class='details'>Thesis figures</h2>"]
    for (scene, f), m in th.groupby(["scene", "factor"], sort=False):
        what, xl = THESIS_FACTORS[f]
        label = sweep.event_label(scene)
        title = f"{label[0].upper()}{label[1:]} vs {what}"
        out.append(f"<h3>{html.escape(title)} · {html.escape(scene)}</h3>")
        out.append(_img(_fig_thesis(m, title, xl, f"{label} (s)", scene), title))
        out.append(_table(m[["level", "n", "mean", "std", "ci_lo", "ci_hi"]]))
    return out


def _notes(t) -> list[str]:
    notes = list(t["notes"]["note"])
    out = ["<h2 id='notes' class='details'>Notes</h2>"]
    if not notes:
        return out + ["<p class='muted'>none</p>"]
    return out + ["<ul class='notes'>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>"]


# --------------------------------------------------------------------------------------------
# markdown
# --------------------------------------------------------------------------------------------
def _md_table(df: pd.DataFrame) -> str:
    if len(df) == 0:
        return "_none_\n"
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        cells = [(f"`{v}`" if isinstance(v, str) and v.startswith("ti-vehsim ") else
                  (v if isinstance(v, str) else S.fmt_num(v))).replace("|", "\\|") for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _markdown(sweep: S.Sweep, compare, t) -> str:
    df = sweep.results
    n_fail = int((df["status"] != "ok").sum())
    d = sweep.design
    md = [f"# Sweep report: {sweep.name}\n",
          f"- scenes: {', '.join(sweep.scenes)}",
          f"- factors: {', '.join(sweep.factors)}",
          f"- design: {d.get('method', 'unknown')}, {len(df)} runs, {n_fail} failed",
          f"- wall time: {S.fmt_num(sweep.manifest.get('wall_time_s'))} s\n"]
    dec = t["decision"]
    if len(dec):
        md += ["## What each factor is worth\n", _md_table(dec)]
    if len(t["points_top"]):
        top = t["points_top"]
        md += ["## Competition points (top 5)\n",
               _md_table(top.head(5).drop(columns=[c for c in top.columns if c.startswith("time_")]))]
    md += ["## Metrics\n", _md_table(t["summary"])]
    if n_fail:
        md += ["## Failures\n", _md_table(t["failures"][t["failures"]["status"] != "ok"])]
    if len(t["comparisons"]):
        md += ["## Comparisons\n"] + [f"- {v}" for v in t["comparisons"]["verdict"]] + [""]
    b = t["best"]
    if len(b):
        md.append("## Best designs (top 3)\n")
        md.append(_md_table(b[b["rank"] <= 3][["scene", "metric", "rank", "mean", "run_id", "replay"]]))
    if len(t["notes"]):
        md += ["## Notes\n"] + [f"- {n}" for n in t["notes"]["note"]] + [""]
    return "\n".join(md)
