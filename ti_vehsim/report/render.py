"""Render a sweep's statistics (``stats.py``) as one self-contained HTML file plus summaries.

``build_report(DIR)`` writes ``report.html`` (plots embedded as base64 PNGs, no scripts, no
external URLs: it opens offline from a file), ``summary.md`` and ``summary.csv`` next to it.
Every number in the HTML comes verbatim from a ``DataFrame`` returned by ``stats.py``.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import stats as S

__all__ = ["build_report", "compute_tables", "THESIS_FACTORS"]

#: factor path -> (figure title, x-axis label) for the thesis figures (with metric event_time)
THESIS_FACTORS = {
    "vehicle.mass.driver": ("Time to 100 m vs driver mass", "driver mass (kg)"),
    "vehicle.powertrain.upshift_rpm": ("Time to 100 m vs upshift rpm", "upshift speed (rpm)"),
}
THESIS_METRIC = "event_time"
_MAX_FAILED_ROWS = 500
_MAX_FACTOR_PLOTS = 9
_DPI = 90
_MAX_VARIANTS = 10


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------
def compute_tables(sweep: S.Sweep, compare: S.Sweep | None = None, *,
                   lower_is_better: Mapping | None = None, units: Mapping | None = None,
                   top_n: int = 10, pareto: Sequence[tuple[str, str]] | None = None,
                   confidence: float = 0.95, seed: int = 0,
                   results_label: str | None = None) -> dict[str, pd.DataFrame]:
    """All tables the report shows, keyed by section.  The renderer uses them verbatim."""
    df, facs, mets = sweep.results, sweep.factors, sweep.metrics
    label = results_label if results_label is not None else str(sweep.path)
    t: dict[str, pd.DataFrame] = {}
    t["summary"] = S.summary_stats(df, mets)
    t["failures"] = S.failure_summary(df)
    t["failed_runs"] = S.failed_runs(df, facs)
    t["sensitivity"] = S.sensitivity(df, facs, mets, sweep.design, confidence=confidence, seed=seed)
    t["main_effects"] = S.main_effects(df, facs, mets, sweep.factor_info, confidence=confidence)
    t["interaction_pairs"], t["interaction_cells"] = S.interactions(
        df, facs, mets, ranking=t["sensitivity"], factor_info=sweep.factor_info)

    cmp = []
    for f in facs:
        info = sweep.factor_info.get(f, {})
        levels = df[f].dropna().unique()
        if info.get("kind") == "discrete" or (info.get("kind") is None and not S._is_numeric(df[f])):
            if 2 <= len(levels):
                cmp.append(S.compare_factor_levels(df, f, mets, baseline=info.get("baseline"),
                                                   factors=facs, lower_is_better=lower_is_better,
                                                   max_variants=_MAX_VARIANTS,
                                                   units=units, confidence=confidence, seed=seed))
    if compare is not None:
        mets2 = [m for m in mets if m in compare.results.columns]
        cmp.append(S.compare_sweeps(df, compare.results, mets2, baseline_label=sweep.name,
                                    variant_label=_other_label(sweep, compare),
                                    lower_is_better=lower_is_better, units=units,
                                    confidence=confidence, seed=seed))
    cmp = [c for c in cmp if len(c)]
    t["comparisons"] = pd.concat(cmp, ignore_index=True) if cmp else pd.DataFrame(columns=S._CMP_COLS)

    t["best"] = S.best_designs(df, facs, mets, n=top_n, lower_is_better=lower_is_better,
                               results_dir=label)
    objs = list(pareto) if pareto else S.objectives(df, mets)[:2]
    t["pareto"] = (S.pareto_front(df, facs, objs[0], objs[1], lower_is_better, results_dir=label)
                   if len(objs) == 2 else pd.DataFrame())
    t["pareto_objectives"] = pd.DataFrame(objs, columns=["scene", "metric"])

    thesis = []
    if THESIS_METRIC in mets:
        for f in THESIS_FACTORS:
            if f in facs:
                thesis.append(S.main_effects(df, [f], [THESIS_METRIC], sweep.factor_info,
                                             n_bins=12, max_levels=50, confidence=confidence))
    th = pd.concat(thesis, ignore_index=True) if thesis else pd.DataFrame()
    if len(th):  # the thesis measured time to 100 m on the acceleration event
        accel = [s for s in th["scene"].unique() if "accel" in s.lower()]
        if accel:
            th = th[th["scene"].isin(accel)].reset_index(drop=True)
    t["thesis"] = th
    return t


def _other_label(a: S.Sweep, b: S.Sweep) -> str:
    return b.name if b.name != a.name else f"{b.name} ({b.path.name})"


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------
def _png(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(fig: Figure, alt: str) -> str:
    return f'<img class="plot" alt="{html.escape(alt)}" src="data:image/png;base64,{_png(fig)}">'


def _all_numeric(s: pd.Series) -> bool:
    """True when every value is a real number (level columns mix numbers and labels)."""
    return bool(len(s)) and all(isinstance(v, (int, float, np.integer, np.floating))
                                and not isinstance(v, bool) for v in s)


def _fig_distribution(values: np.ndarray, row: pd.Series, scene: str, metric: str) -> Figure:
    fig = Figure(figsize=(9, 3.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.hist(values, bins=min(40, max(5, int(np.sqrt(len(values))))), color="#4c78a8", alpha=0.85)
    ax2.ecdf(values, color="#4c78a8")
    marks = [("mean", row["mean"], "#d62728", "-"), ("median", row["median"], "#2ca02c", "--"),
             ("p5", row["p5"], "#7f7f7f", ":"), ("p95", row["p95"], "#7f7f7f", ":")]
    for ax in (ax1, ax2):
        for name, val, c, ls in marks:
            ax.axvline(val, color=c, ls=ls, lw=1.2, label=f"{name} {S.fmt_num(val)}")
        ax.set_xlabel(metric)
    ax1.set_ylabel("runs")
    ax2.set_ylabel("fraction of runs ≤ x")
    ax1.set_title(f"{scene}: {metric} histogram (n={len(values)})", fontsize=10)
    ax2.set_title(f"{scene}: {metric} ECDF", fontsize=10)
    ax2.legend(fontsize=7, loc="lower right")
    return fig


def _fig_main_effects(me: pd.DataFrame, order: list[str], scene: str, metric: str) -> Figure:
    facs = order[:_MAX_FACTOR_PLOTS]
    ncol = min(3, len(facs))
    nrow = int(np.ceil(len(facs) / ncol))
    fig = Figure(figsize=(3.3 * ncol, 2.7 * nrow), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    for ax, f in zip(axes, facs):
        m = me[me["factor"] == f]
        numeric = _all_numeric(m["x"])
        x = m["x"].to_numpy(dtype=float) if numeric else np.arange(len(m))
        lo, hi = m["ci_lo"].to_numpy(dtype=float), m["ci_hi"].to_numpy(dtype=float)
        if numeric:
            ax.plot(x, m["mean"], "o-", color="#1f77b4", ms=4)
            ax.fill_between(x, lo, hi, color="#1f77b4", alpha=0.25, lw=0)
        else:
            mean = m["mean"].to_numpy(dtype=float)
            err = np.nan_to_num(np.vstack([mean - lo, hi - mean]))
            ax.errorbar(x, mean, yerr=err, fmt="o", color="#1f77b4", ms=5, capsize=4)
            ax.set_xticks(x, m["level"], fontsize=7)
            ax.set_xlim(-0.5, len(x) - 0.5)
        ax.set_xlabel(f + (" (binned)" if m["binned"].any() else ""), fontsize=8)
        ax.set_ylabel(metric, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(facs):]:
        ax.set_visible(False)
    fig.suptitle(f"{scene}: main effects on {metric} (mean, 95% CI band)", fontsize=10)
    return fig


def _fig_interactions(pairs: pd.DataFrame, cells: pd.DataFrame, scene: str, metric: str) -> Figure:
    n = len(pairs)
    fig = Figure(figsize=(3.6 * n, 3.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n, squeeze=False)).ravel()
    for ax, (_, p) in zip(axes, pairs.iterrows()):
        c = cells[(cells["factor_a"] == p["factor_a"]) & (cells["factor_b"] == p["factor_b"])]
        numeric = _all_numeric(c["x_a"])
        lv_a = list(dict.fromkeys(c["level_a"]))
        for lb, h in c.groupby("level_b", sort=False):
            x = h["x_a"].to_numpy(dtype=float) if numeric else [lv_a.index(v) for v in h["level_a"]]
            ax.plot(x, h["mean"], "o-", ms=3, label=f"{lb}")
        if not numeric:
            ax.set_xticks(range(len(lv_a)), lv_a, fontsize=7)
        ax.set_xlabel(p["factor_a"], fontsize=8)
        ax.set_ylabel(f"mean {metric}", fontsize=8)
        ax.set_title(f"× {p['factor_b']}: {S.fmt_num(100 * p['interaction_share'], 3)}% of variance",
                     fontsize=8)
        ax.legend(title=p["factor_b"], fontsize=6, title_fontsize=6)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{scene}: two-factor interactions on {metric}", fontsize=10)
    return fig


def _fig_sensitivity(s: pd.DataFrame, scene: str, metric: str) -> Figure:
    s = s.sort_values("rank", ascending=False)  # most important at the top
    fig = Figure(figsize=(6.5, 0.45 * len(s) + 1.3), layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(s))
    if (s["method"] == "sobol").all():
        ax.barh(y + 0.2, s["ST"], 0.38, xerr=s["ST_conf"], color="#e45756", label="total ST", capsize=2)
        ax.barh(y - 0.2, s["S1"], 0.38, xerr=s["S1_conf"], color="#4c78a8", label="first-order S1",
                capsize=2)
        ax.set_xlabel("Sobol index (95% bootstrap CI)")
    else:
        err = np.vstack([s["src"] - s["src_lo"], s["src_hi"] - s["src"]])
        ax.barh(y + 0.2, s["src"], 0.38, xerr=err, color="#4c78a8", label="SRC", capsize=2)
        ax.barh(y - 0.2, s["spearman"], 0.38, color="#f58518", label="Spearman ρ")
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel("standardised coefficient (95% CI) / rank correlation")
    ax.set_yticks(y, s["factor"], fontsize=8)
    ax.legend(fontsize=7)
    ax.set_title(f"{scene}: what matters most for {metric}", fontsize=10)
    return fig


def _fig_pareto(p: pd.DataFrame, ca: str, cb: str) -> Figure:
    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    ax = fig.subplots()
    off = p[~p["on_front"]]
    on = p[p["on_front"]].sort_values(ca)
    ax.scatter(off[ca], off[cb], s=10, color="#bbbbbb", label="design points")
    ax.plot(on[ca], on[cb], "o-", color="#d62728", ms=5, label=f"Pareto front ({len(on)})")
    ax.set_xlabel(ca)
    ax.set_ylabel(cb)
    ax.legend(fontsize=8)
    ax.set_title("Pareto front (mean over replicates)", fontsize=10)
    return fig


def _fig_thesis(m: pd.DataFrame, title: str, xlabel: str, scene: str) -> Figure:
    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.subplots()
    x = m["x"].to_numpy(dtype=float)
    lo = m["mean"] - m["ci_lo"]
    hi = m["ci_hi"] - m["mean"]
    ax.errorbar(x, m["mean"], yerr=np.vstack([lo.fillna(0), hi.fillna(0)]), fmt="o-", capsize=3,
                color="#1f77b4", label="mean, 95% CI")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("time to 100 m (s)")
    ax.set_title(f"{title} ({scene})", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _fig_forest(c: pd.DataFrame, metric: str) -> Figure:
    fig = Figure(figsize=(7, 0.4 * len(c) + 1.2), layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(c))[::-1]
    err = np.vstack([(c["diff"] - c["ci_lo"]).fillna(0), (c["ci_hi"] - c["diff"]).fillna(0)])
    sig = c["significant"].to_numpy(dtype=bool)
    for mask, col in ((sig, "#d62728"), (~sig, "#7f7f7f")):
        if mask.any():
            ax.errorbar(c["diff"].to_numpy()[mask], y[mask], xerr=err[:, mask], fmt="o", ms=4,
                        color=col, ecolor=col, capsize=3)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y, [f"{v} vs {b} · {s}" for v, b, s in zip(c["variant"], c["baseline"], c["scene"])],
                  fontsize=7)
    ax.set_xlabel(f"{metric}: variant − baseline (95% bootstrap CI); red = significant")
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
.scroll{overflow-x:auto}
"""


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------
def build_report(results_dir, metrics: Sequence[str] | None = None, compare_dir=None, out=None, *,
                 lower_is_better: Mapping | None = None, units: Mapping | None = None,
                 top_n: int = 10, pareto: Sequence[tuple[str, str]] | None = None,
                 confidence: float = 0.95, seed: int = 0) -> Path:
    """Write a self-contained HTML report of the sweep in ``results_dir``; return its path.

    ``metrics``: metric columns to report (default: the manifest's).  ``compare_dir``: a second
    sweep; the sweep in ``results_dir`` is the baseline and differences are
    ``compare_dir - results_dir``.  ``out``: the HTML path (default ``results_dir/report.html``;
    a directory means ``out/report.html``); ``summary.md`` and ``summary.csv`` are written next
    to it.  ``pareto``: two (scene, metric) objectives (default: the first two with data).
    ``lower_is_better``: ``{metric: False}`` for metrics where higher is better.
    """
    sweep = S.load_sweep(results_dir, metrics)
    compare = S.load_sweep(compare_dir, sweep.metrics) if compare_dir is not None else None
    out = Path(out) if out is not None else Path(results_dir) / "report.html"
    if out.is_dir() or (out.suffix.lower() not in (".html", ".htm") and not out.exists()):
        out = out / "report.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    label = str(results_dir)
    t = compute_tables(sweep, compare, lower_is_better=lower_is_better, units=units, top_n=top_n,
                       pareto=pareto, confidence=confidence, seed=seed, results_label=label)

    body: list[str] = []
    toc = [("overview", "Overview"), ("distributions", "Distributions"),
           ("effects", "Main effects & interactions"), ("sensitivity", "Sensitivity"),
           ("comparisons", "Comparisons"), ("best", "Best designs")]
    if len(t["thesis"]):
        toc.append(("thesis", "Thesis figures"))
    body.append(f"<h1>Sweep report: {html.escape(sweep.name)}</h1>")
    body.append("<nav>" + "".join(f"<a href='#{a}'>{html.escape(n)}</a>" for a, n in toc) + "</nav>")
    body += _overview(sweep, compare, t)
    body += _distributions(sweep, t)
    body += _effects(sweep, t)
    body += _sensitivity(t)
    body += _comparisons(t, compare is not None, sweep, compare)
    body += _best(t)
    if len(t["thesis"]):
        body += _thesis(t)
    gen = _dt.datetime.now().isoformat(timespec="seconds")
    from .. import __version__
    body.append(f"<p class='muted'>generated by ti_vehsim {html.escape(__version__)} on {gen}</p>")
    doc = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
           f"<title>Sweep report: {html.escape(sweep.name)}</title><style>{_CSS}</style></head>"
           "<body>" + "\n".join(body) + "</body></html>")
    out.write_text(doc, encoding="utf-8")
    t["summary"].to_csv(out.parent / "summary.csv", index=False)
    (out.parent / "summary.md").write_text(_markdown(sweep, compare, t), encoding="utf-8")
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
    out = ["<h2 id='overview'>Overview</h2>", f"<table class='kv'>{rows}</table>"]
    finfo = []
    for f in sweep.factors:
        i = sweep.factor_info.get(f, {})
        rng = i.get("bounds", i.get("levels", ""))
        finfo.append({"factor": f, "kind": i.get("kind", ""), "bounds / levels": str(rng),
                      "distinct values": int(df[f].nunique())})
    out += ["<h3>Factors</h3>", _table(pd.DataFrame(finfo))]
    out += ["<h3>Run status</h3>", _table(t["failures"])]
    out += [f"<h3>Failed runs ({len(t['failed_runs'])})</h3>",
            "<div class='scroll'>" + _table(t["failed_runs"], max_rows=_MAX_FAILED_ROWS) + "</div>"]
    return out


def _distributions(sweep: S.Sweep, t) -> list[str]:
    out = ["<h2 id='distributions'>Distributions</h2>",
           "<p class='muted'>ok runs only; std with ddof=1; percentiles by linear interpolation.</p>",
           "<div class='scroll'>" + _table(t["summary"]) + "</div>"]
    df = sweep.results
    for _, row in t["summary"].iterrows():
        if row["n_ok"] == 0:
            continue
        g = df[df["scene"] == row["scene"]]
        v = S._values(g, row["metric"])[row["metric"]].to_numpy(dtype=float)
        out.append(f"<h3>{html.escape(row['scene'])} · {html.escape(row['metric'])}</h3>")
        out.append(_img(_fig_distribution(v, row, row["scene"], row["metric"]),
                        f"distribution of {row['metric']} on {row['scene']}"))
    return out


def _effects(sweep: S.Sweep, t) -> list[str]:
    out = ["<h2 id='effects'>Main effects &amp; interactions</h2>",
           "<p class='muted'>Mean of ok runs per factor level (continuous factors in quantile bins) "
           "with the 95% t confidence interval of the mean. Interaction strength: share of the "
           "metric's variance explained by the two-factor interaction beyond both main effects "
           "(two-way ANOVA).</p>"]
    me, sens = t["main_effects"], t["sensitivity"]
    pairs, cells = t["interaction_pairs"], t["interaction_cells"]
    for (scene, metric), m in me.groupby(["scene", "metric"], sort=False):
        r = sens[(sens["scene"] == scene) & (sens["metric"] == metric)]
        order = [f for f in r.sort_values("rank")["factor"] if f in set(m["factor"])]
        order += [f for f in dict.fromkeys(m["factor"]) if f not in order]
        out.append(f"<h3>{html.escape(scene)} · {html.escape(metric)}</h3>")
        out.append(_img(_fig_main_effects(m, order, scene, metric), f"main effects on {metric}"))
        out.append("<details><summary>main-effects table</summary><div class='scroll'>"
                   + _table(m) + "</div></details>")
        p = pairs[(pairs["scene"] == scene) & (pairs["metric"] == metric)]
        if len(p):
            c = cells[(cells["scene"] == scene) & (cells["metric"] == metric)]
            out.append(_img(_fig_interactions(p, c, scene, metric), f"interactions on {metric}"))
            out.append(_table(p))
            out.append("<details><summary>interaction cell means</summary><div class='scroll'>"
                       + _table(c) + "</div></details>")
    return out


def _sensitivity(t) -> list[str]:
    sens = t["sensitivity"]
    out = ["<h2 id='sensitivity'>Sensitivity: what matters most</h2>",
           "<p class='muted'>Sobol first-order (S1) and total (ST) indices with SALib bootstrap "
           "95% CIs on Saltelli designs; otherwise standardised regression coefficients (OLS on "
           "z-scores, t CIs) and Spearman rank correlations.</p>"]
    for (scene, metric), s in sens.groupby(["scene", "metric"], sort=False):
        out.append(f"<h3>{html.escape(scene)} · {html.escape(metric)}</h3>")
        fallback = {n.split("; ")[0] for n in s["note"].dropna() if n.startswith("Sobol not possible")}
        for n in sorted(fallback):
            out.append(f"<p class='muted'>{html.escape(n)}</p>")
        if len(s):
            out.append(_img(_fig_sensitivity(s, scene, metric), f"sensitivity of {metric}"))
        cols = (["factor", "rank", "S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi", "n"]
                if (s["method"] == "sobol").all() else
                ["factor", "rank", "src", "src_lo", "src_hi", "spearman", "spearman_p", "r2", "n"])
        if s["note"].fillna("").str.len().gt(0).any():
            cols.append("note")
        out.append(_table(s[cols]))
    return out


def _comparisons(t, have_compare: bool, sweep, compare) -> list[str]:
    c = t["comparisons"]
    out = ["<h2 id='comparisons'>Comparisons</h2>",
           "<p class='muted'>Difference = variant − baseline; 95% percentile bootstrap CI of the "
           "mean difference; Welch's t-test, or the paired t-test (effect size d_z) when runs share "
           "random numbers (same seed per replicate). Significant at p&lt;0.05.</p>"]
    if have_compare:
        out.append(f"<p>Baseline sweep: <b>{html.escape(sweep.name)}</b>; variant sweep: "
                   f"<b>{html.escape(_other_label(sweep, compare))}</b>.</p>")
    if len(c) == 0:
        out.append("<p class='muted'>No discrete factor and no second sweep to compare.</p>")
        return out
    out.append("<ul>" + "".join(
        f"<li class='verdict{' sig' if s else ''}'>{html.escape(v)}</li>"
        for v, s in zip(c["verdict"], c["significant"])) + "</ul>")
    for metric, cm in c.groupby("metric", sort=False):
        out.append(_img(_fig_forest(cm, metric), f"comparison forest plot for {metric}"))
    shown = c.drop(columns=["verdict", "kind", "factor", "paired", "better"])
    out.append("<div class='scroll'>" + _table(shown) + "</div>")
    for f in sweep.factors:
        n_lv = sweep.results[f].nunique()
        if f in set(c["factor"]) and n_lv - 1 > (c["factor"] == f).groupby(
                [c["scene"], c["metric"]]).sum().max():
            out.append(f"<p class='muted'>{html.escape(f)}: only the first "
                       f"{_MAX_VARIANTS} of {n_lv - 1} variant levels are compared.</p>")
    return out


def _best(t) -> list[str]:
    b, p = t["best"], t["pareto"]
    out = ["<h2 id='best'>Best designs</h2>",
           "<p class='muted'>Design points ranked by mean over ok replicates (points with a failed "
           "run excluded). Replay a row in the viewer with its command.</p>"]
    for (scene, metric), g in b.groupby(["scene", "metric"], sort=False):
        out.append(f"<h3>{html.escape(scene)} · {html.escape(metric)}</h3>")
        out.append("<div class='scroll'>" + _table(g.drop(columns=["scene", "metric"])) + "</div>")
    if len(p):
        objs = t["pareto_objectives"]
        ca, cb = [f"{s}:{m}" for s, m in objs.itertuples(index=False)]
        out.append(f"<h3>Pareto front: {html.escape(ca)} vs {html.escape(cb)}</h3>")
        out.append(_img(_fig_pareto(p, ca, cb), "Pareto front"))
        out.append("<div class='scroll'>" + _table(p[p["on_front"]].drop(columns=["on_front"])) + "</div>")
    return out


def _thesis(t) -> list[str]:
    th = t["thesis"]
    out = ["<h2 id='thesis'>Thesis figures</h2>"]
    for (scene, f), m in th.groupby(["scene", "factor"], sort=False):
        title, xl = THESIS_FACTORS[f]
        out.append(f"<h3>{html.escape(title)} · {html.escape(scene)}</h3>")
        out.append(_img(_fig_thesis(m, title, xl, scene), title))
        out.append(_table(m[["level", "n", "mean", "std", "ci_lo", "ci_hi"]]))
    return out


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
          f"- wall time: {S.fmt_num(sweep.manifest.get('wall_time_s'))} s\n",
          "## Metrics\n", _md_table(t["summary"])]
    if n_fail:
        md += ["## Failures\n", _md_table(t["failures"][t["failures"]["status"] != "ok"])]
    s = t["sensitivity"]
    if len(s):
        md.append("## What matters most\n")
        for (scene, metric), g in s.groupby(["scene", "metric"], sort=False):
            top = g.sort_values("rank").head(3)
            key = "ST" if (g["method"] == "sobol").all() else "src"
            md.append(f"- {scene} {metric}: " + ", ".join(
                f"{f} ({key} {S.fmt_num(v, 3)})" for f, v in zip(top["factor"], top[key])))
        md.append("")
    if len(t["comparisons"]):
        md += ["## Comparisons\n"] + [f"- {v}" for v in t["comparisons"]["verdict"]] + [""]
    b = t["best"]
    if len(b):
        md.append("## Best designs (top 3)\n")
        md.append(_md_table(b[b["rank"] <= 3][["scene", "metric", "rank", "mean", "run_id", "replay"]]))
    return "\n".join(md)
