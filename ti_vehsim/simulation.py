"""Public API: run a scene for one or many parameter sets as one batch.

    >>> from ti_vehsim import simulate
    >>> runs = simulate("scenes/fs_accel_75m.yaml", [{"vehicle.mass.driver": 60}, {"vehicle.mass.driver": 90}])
    >>> [r.metrics["event_time"] for r in runs]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from .config.load import LoadedScene
from .engine import params as P
from .engine.params import shared_key, vehicle_geometry
from .engine.batch import ensure_init, get_batch
from .engine.layout import PARAM_LAYOUT, PARAM_WIDTH, STATE_LAYOUT, STATE_WIDTH, TRACE_CHANNELS, pack_host
from .metrics import ALL_METRICS
from .model import driver, road
from .model.codes import STATUS_MESSAGES, STATUS_NAMES, Status
from .model.path import path_arrays

if TYPE_CHECKING:
    import pandas as pd  # imported where traces are built: it costs ~0.4 s at start-up


@dataclass
class RunResult:
    overrides: dict[str, Any]
    status: str
    message: str
    metrics: dict[str, float]
    trace: pd.DataFrame | None = None
    geometry: dict[str, Any] = field(default_factory=dict)
    scene: str = ""
    plan: np.ndarray | None = None  # the driver's planned speed at each path station (traced runs)
    splits: np.ndarray | None = None  # times [s] the timing boundaries of a track were crossed
    sectors_per_lap: int = 0
    closed: bool = False

    def laps(self) -> pd.DataFrame | None:
        """Per-lap and per-sector times (:func:`ti_vehsim.lapsim.lap_table`), None off a track."""
        if self.splits is None or not len(self.splits):
            return None
        from .lapsim import lap_table

        finish = self.metrics.get("event_time") if self.status == "ok" else None
        return lap_table(self.splits, self.sectors_per_lap, self.closed, finish)

    def as_json(self) -> dict[str, Any]:
        return {
            "overrides": self.overrides,
            "status": self.status,
            "message": self.message,
            "metrics": {k: (None if not math.isfinite(v) else float(v)) for k, v in self.metrics.items()},
        }


def run_loaded(loaded: Sequence[LoadedScene], overrides: Sequence[Mapping[str, Any]] | None = None, *,
               trace_runs: Sequence[int] | bool = False, arch: str = "cpu", fp: str = "f32",
               on_progress: Callable[[int, int], None] | None = None,
               chunk_steps: int = 4000) -> list[RunResult]:
    """Simulate already-loaded scenes (any mix; grouped into batches of shared scene structure)."""
    n = len(loaded)
    overrides = list(overrides) if overrides is not None else [{} for _ in range(n)]
    if trace_runs is True:
        traced = set(range(n))
    elif trace_runs is False:
        traced = set()
    else:
        traced = set(int(i) for i in trace_runs)
    traced |= {i for i, ls in enumerate(loaded) if ls.scene.response is not None}
    types = ensure_init(arch, fp)
    results: list[RunResult | None] = [None] * n
    groups: dict[tuple, list[int]] = {}
    for i, ls in enumerate(loaded):
        groups.setdefault(shared_key(ls), []).append(i)
    for idx in groups.values():
        res = _run_group([loaded[i] for i in idx], [overrides[i] for i in idx],
                         [j for j, i in enumerate(idx) if i in traced], types, on_progress, chunk_steps)
        for i, r in zip(idx, res):
            results[i] = r
    return results  # type: ignore[return-value]


def _launch(scene, params: np.ndarray, state: np.ndarray, max_steps: int, n_traced: int, n_trace: int, types,
            on_progress, chunk_steps: int):
    """Upload the packed lanes of one batch (runs sharing ``scene``'s sectors, road and path) and step
    them to the end; returns the batch (for its results) and the path."""
    path = path_arrays(scene)
    n = params.shape[0]
    batch = get_batch(types, n, len(path.x))
    batch.upload(params, state, driver.sector_arrays(scene, path), road.scene_arrays(scene), path, n_traced, n_trace)
    cb = None
    if on_progress is not None:
        cb = lambda done, running: on_progress(n - running, n)  # noqa: E731
    batch.run(max_steps, chunk_steps, cb)
    return batch, path


def _statuses(checks: dict) -> tuple[list[Status], np.ndarray]:
    codes = [Status(int(c)) for c in checks["status"]]
    codes = [Status.TIMEOUT if c == Status.RUNNING else c for c in codes]  # the step budget ran out at max_time
    return codes, checks["status_time"].astype(np.float64)


def _message(code: Status, t_status: float) -> str:
    msg = STATUS_MESSAGES[code]
    return msg if code == Status.OK else f"{msg} (t = {t_status:.3f} s)"


def run_packed(scene: LoadedScene, params: np.ndarray, state: np.ndarray, max_steps: int, *, arch: str = "cpu",
               fp: str = "f32", on_progress: Callable[[int, int], None] | None = None,
               chunk_steps: int = 4000) -> tuple[list[str], list[str], dict[str, np.ndarray]]:
    """Simulate lanes whose packed parameters and initial state are built already
    (``engine.params.lane_matrices``), untraced, all sharing ``scene``'s sectors, road and path:
    (status names, messages, every metric as an (n,) float64 array), as :func:`run_loaded` gives
    them run by run."""
    types = ensure_init(arch, fp)
    batch, path = _launch(scene.scene, params, state, max_steps, 0, 0, types, on_progress, chunk_steps)
    metrics, st, _, splits = batch.download()
    codes, t_status = _statuses(st["checks"])
    n = len(codes)
    out = {k: np.asarray(v, dtype=np.float64) for k, v in metrics.items()}
    ok = np.array([c == Status.OK for c in codes], dtype=bool)
    out["event_time"] = np.where(ok, t_status, np.nan)
    out["status_time"] = t_status
    if scene.scene.track is not None:
        laps = [lap_metrics(splits[k, : int(st["path"]["next_split"][k])], path) for k in range(n)]
        for name in sorted({name for m in laps for name in m}):
            before = out.get(name, np.full(n, np.nan))
            out[name] = np.array([m.get(name, before[k]) for k, m in enumerate(laps)], dtype=np.float64)
    else:
        out["plan_lap_time"] = np.full(n, np.nan)
    for k in ALL_METRICS:
        if k not in out:
            out[k] = np.full(n, np.nan)
    return [STATUS_NAMES[c] for c in codes], [_message(c, t) for c, t in zip(codes, t_status.tolist())], out


def _lane_result(metrics: dict, state: dict, splits: np.ndarray, codes, t_statuses, lane: int, on_track: bool,
                 path) -> tuple[str, str, dict[str, float], np.ndarray | None]:
    """One lane's status name, message, metrics and split times from a downloaded batch."""
    code = codes[lane]
    t_status = float(t_statuses[lane])
    m = {k: float(v[lane]) for k, v in metrics.items()}
    m["event_time"] = t_status if code == Status.OK else float("nan")
    m["status_time"] = t_status
    split_times = None
    if on_track:
        split_times = splits[lane, : int(state["path"]["next_split"][lane])].astype(np.float64)
        m.update(lap_metrics(split_times, path))
    else:
        m["plan_lap_time"] = float("nan")
    return STATUS_NAMES[code], _message(code, t_status), m, split_times


def _fill_metrics(m: dict[str, float]) -> None:
    """Every metric in a result: NaN for those the run does not have, after the ones it has."""
    for k in ALL_METRICS:
        m.setdefault(k, float("nan"))


def _run_group(loaded, overrides, traced, types, on_progress, chunk_steps) -> list[RunResult]:
    first = loaded[0]
    slots = {lane: k for k, lane in enumerate(traced)}
    prow, srow, max_steps = P.batch_rows(loaded, lambda lane: slots.get(lane, -1))
    n_trace = P.trace_length(max_steps, prow) if traced else 0
    batch, path = _launch(first.scene, pack_host(prow, PARAM_LAYOUT, PARAM_WIDTH),
                          pack_host(srow, STATE_LAYOUT, STATE_WIDTH), max_steps, len(traced), n_trace, types,
                          on_progress, chunk_steps)
    metrics, state, traces, splits = batch.download()
    plans = batch.plans() if (traced and first.scene.track is not None) else None
    out = []
    codes, t_statuses = _statuses(state["checks"])
    for lane, ls in enumerate(loaded):
        status, msg, m, split_times = _lane_result(metrics, state, splits, codes, t_statuses, lane,
                                                   first.scene.track is not None, path)
        trace = None
        if lane in slots:
            k = int(state["clock"]["n_trace"][lane])
            arr = traces[slots[lane], :k].astype(np.float64)
            import pandas as pd

            trace = pd.DataFrame(arr, columns=list(TRACE_CHANNELS))
            trace["gear"] = trace["gear"].round().astype(int)
        if ls.scene.response == "step_steer":
            m.update(step_steer_metrics(trace, ls))
        _fill_metrics(m)
        plan = plans[lane, : len(path.x)].copy() if (plans is not None and trace is not None) else None
        out.append(RunResult(dict(overrides[lane]), status, msg, m, trace, vehicle_geometry(ls.vehicle), ls.scene.name,
                             plan, split_times, len(path.sector_bounds) - 1, bool(path.closed)))
    return out


def _run_prepared(prepared, sets: Sequence[Mapping[str, Any]], arch: str, fp: str,
                  on_progress: Callable[[int, int], None] | None, chunk_steps: int) -> list[RunResult]:
    """Untraced runs prepared as lanes (``sweep.launch.Preparer``, asked for the geometry): each launch
    straight from its packed arrays, the runs it could not take loaded on their own; in ``sets``' order."""
    types = ensure_init(arch, fp)
    n = len(sets)
    results: list[RunResult | None] = [None] * n
    done = 0

    def progress(before: int):
        return None if on_progress is None else (lambda d, total: on_progress(before + d, n))

    for la in prepared.launches:
        k = len(la.lanes)
        batch, path = _launch(la.scene.scene, la.params, la.state, la.max_steps, 0, 0, types, progress(done),
                              chunk_steps)
        metrics, state, _, splits = batch.download()
        codes, t_statuses = _statuses(state["checks"])
        for lane, pos in enumerate(la.lanes):
            status, msg, m, split_times = _lane_result(metrics, state, splits, codes, t_statuses, lane,
                                                       la.scene.scene.track is not None, path)
            _fill_metrics(m)
            name, geometry = la.described[lane]
            results[pos] = RunResult(dict(sets[pos]), status, msg, m, None, geometry, name, None, split_times,
                                     len(path.sector_bounds) - 1, bool(path.closed))
        done += k
    if prepared.loaded:
        alone = run_loaded(prepared.loaded, [sets[pos] for pos in prepared.loaded_lanes], arch=arch, fp=fp,
                           on_progress=progress(done), chunk_steps=chunk_steps)
        for pos, r in zip(prepared.loaded_lanes, alone):
            results[pos] = r
    return results  # type: ignore[return-value]


def lap_metrics(split_times: np.ndarray, path) -> dict[str, float]:
    """Lap and sector times from the split times taken at the path's timing boundaries."""
    out: dict[str, float] = {}
    nb = len(path.sector_bounds) - 1  # sectors per lap
    times = np.concatenate([[0.0], split_times])
    sector_times = np.diff(times)
    for k in range(min(nb, 8, len(sector_times))):
        out[f"sector_{k + 1}_time"] = float(sector_times[k])
    if path.closed:
        laps = len(split_times) // nb
        lap_ends = times[nb::nb][:laps]
        lap_times = np.diff(np.concatenate([[0.0], lap_ends]))
        out["laps"] = float(laps)
        if laps:
            out["lap_time"] = float(lap_times[0])
            out["best_lap_time"] = float(lap_times.min())
            out["mean_lap_time"] = float(lap_times.mean())
    elif len(split_times) >= nb:
        out["lap_time"] = float(times[nb])
    if path.timed_sectors and len(sector_times) > max(path.timed_sectors):
        out["skidpad_time"] = float(np.mean([sector_times[k] for k in path.timed_sectors]))
    return out


def step_steer_metrics(trace: pd.DataFrame | None, ls: LoadedScene) -> dict[str, float]:
    """ISO 7401 step steer: steady yaw-rate gain, response time (50 % steer to 90 % yaw rate), peak time
    and overshoot, from the recorded response of the last (fixed-steer) sector."""
    nan = float("nan")
    out = {"yaw_rate_gain": nan, "yaw_rate_rise_time": nan, "yaw_rate_peak_time": nan, "yaw_rate_overshoot": nan}
    if trace is None or len(trace) < 10:
        return out
    secs = ls.scene.manoeuvre.sectors
    fixed = [i for i, s in enumerate(secs) if s.steer == "fixed"]
    if not fixed:
        return out
    target = secs[fixed[0]].steer_deg * math.pi / 180.0
    t, steer, r = trace["t"].to_numpy(), trace["steer"].to_numpy(), trace["yaw_rate"].to_numpy()
    half = np.nonzero(np.abs(steer) >= 0.5 * abs(target))[0]
    if not len(half) or target == 0.0:
        return out
    t50 = t[half[0]]
    t_end = t[-1]
    steady = (t >= t_end - 1.0)
    if t_end - t50 < 2.0 or not steady.any():
        return out
    r_ss = float(np.mean(r[steady]))
    out["yaw_rate_gain"] = r_ss / float(np.mean(steer[steady]))
    after = t >= t50
    ra, ta = r[after] * np.sign(r_ss), t[after]
    rise = np.nonzero(ra >= 0.9 * abs(r_ss))[0]
    if len(rise):
        out["yaw_rate_rise_time"] = float(ta[rise[0]] - t50)
    k = int(np.argmax(ra))
    out["yaw_rate_peak_time"] = float(ta[k] - t50)
    out["yaw_rate_overshoot"] = float(max(ra[k] / abs(r_ss) - 1.0, 0.0)) if r_ss != 0 else nan
    return out


def simulate(scene: str | Path | Mapping[str, Any],
             overrides: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None, *,
             vehicle: str | Path | Mapping[str, Any] | None = None,
             traces: bool | Sequence[int] = True, arch: str = "cpu", fp: str = "f32",
             on_progress: Callable[[int, int], None] | None = None) -> list[RunResult]:
    """Run ``scene`` once per override set (all in one batch). Returns one RunResult per set, with
    SI metrics and, where asked, the decimated trace as a DataFrame.

    ``scene`` is a scene YAML file or a mapping of the same keys, whose ``vehicle:`` (and ``track:``)
    may be a file name (read from the working directory) or a mapping; ``vehicle`` (a file or a
    mapping) replaces the scene's vehicle. Mappings are validated as files are, and a mistake is the
    same one-line :class:`~ti_vehsim.config.load.ConfigError`, naming ``<scene mapping>`` or
    ``<vehicle mapping>`` where a file name would stand."""
    if overrides is None:
        sets: list[Mapping[str, Any]] = [{}]
    elif isinstance(overrides, Mapping):
        sets = [overrides]
    else:
        sets = list(overrides) or [{}]
    from .sweep.resources import load_checked, prepare_checked

    if traces is False or (not isinstance(traces, bool) and not len(traces)):
        # untraced: validated once per scene, the runs' numbers applied as arrays over the lanes
        prepared = prepare_checked(scene, sets, fp, vehicle)  # refuses a batch that would not fit in memory
        return _run_prepared(prepared, sets, arch, fp, on_progress, 4000)
    loaded = load_checked(scene, sets, traces, fp, vehicle)
    return run_loaded(loaded, sets, trace_runs=traces, arch=arch, fp=fp, on_progress=on_progress)
