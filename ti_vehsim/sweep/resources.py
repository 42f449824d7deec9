"""Memory estimate of a kernel launch, the memory this process may use, and chunk sizes that fit.

A launch of ``n`` vehicles holds:

* on the device, the parameter, state and metric structs (``PARAM_WIDTH + STATE_WIDTH +
  METRIC_WIDTH`` reals) and each lane's speed plan along the path and split times, all allocated
  for the whole capacity bucket (``engine.batch.capacity_for``: at least 4096 lanes) and the
  path's capacity bucket (2048 stations, else the next power of two): one car on a 90 km track
  holds a 4096 x 262 144 plan;
* on the host, the packed float64 upload and download matrices and the Python objects of each run
  (the validated scene and vehicle, the result): ``HOST_OBJECT_BYTES``, measured at about 30 kB
  and taken as 48 kB;
* for a traced vehicle (``simulate --out``, a replay, or a scene with ``response:``, e.g. ISO 7401
  step steer, traced for its metrics), ``samples x N_CHANNELS`` float64 values three times (the
  trace array, its float64 copy and the DataFrame), and, on a track, a host copy of the plans.

The trace length of a run follows from its ``dt``, ``limits.max_time`` and ``trace_hz``; a sweep
whose factors (or derived values) change them is sized for the run that needs the most.

The budget is ``TI_VEHSIM_MEMORY_LIMIT`` (bytes, or with a K/M/G/T suffix) if set, else 60 % of the
memory available now (``/proc/meminfo`` MemAvailable, and the cgroup limit where there is one).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..config.load import LoadedScene
from ..engine.batch import capacity_for
from ..engine.layout import METRIC_WIDTH, N_CHANNELS, PARAM_WIDTH, STATE_WIDTH
from .base import SweepError

HOST_OBJECT_BYTES = 48 * 1024
BUDGET_FRACTION = 0.6
# chunk sizes tried, largest first, when a launch must shrink (the engine pads every launch to its
# capacity buckets, engine.batch.capacity_for, so the device part of the estimate uses those)
BUCKETS = (16384, 4096, 1024, 256, 64)
PATH_BUCKET = 2048  # engine.batch.get_batch: the path capacity of most tracks
PATH_PAD = 16       # model.path: stations of margin on each side of the x/y fields
MAX_SPLITS = 128    # model.path: timing lines per lane
MAX_BUDGET = 1 << 60


class ResourceError(SweepError):
    """A run or batch that would need more memory than this process may use (one message, exit 2)."""


def real_bytes(fp: str) -> int:
    return 8 if fp == "f64" else 4


# --------------------------------------------------------------------------------------------
# sizes of one run
# --------------------------------------------------------------------------------------------
def _samples(dt: float, max_time: float, trace_hz: float, batch_steps: int | None = None) -> int:
    """Trace samples the engine allocates per traced run (``engine.params.trace_length``)."""
    max_steps = int(math.ceil(max_time / dt)) + 2 if batch_steps is None else batch_steps
    every = max(1, int(round(1.0 / (trace_hz * dt))))
    return int(math.ceil(max_steps / every)) + 3


def trace_samples(loaded: LoadedScene) -> int:
    """Samples the engine records per traced vehicle of this scene."""
    sc = loaded.scene
    return _samples(sc.dt, sc.limits.max_time, sc.trace_hz)


def traced(loaded: LoadedScene) -> bool:
    return loaded.scene.response is not None


def path_stations(loaded: LoadedScene) -> int:
    """Stations of the path the scene's vehicles follow (its track, the ISO 4138 circle, or none)."""
    from ..model.path import path_arrays

    return len(path_arrays(loaded.scene).x)


def path_capacity(stations: int) -> int:
    """The path capacity the engine allocates for a path (``engine.batch.get_batch``)."""
    return PATH_BUCKET if stations <= PATH_BUCKET else 1 << math.ceil(math.log2(stations))


# --------------------------------------------------------------------------------------------
# a launch
# --------------------------------------------------------------------------------------------
@dataclass
class Need:
    """Estimated peak memory of one launch, by part (bytes)."""
    n: int
    capacity: int
    stations: int
    n_traced: int
    samples: int
    fp: str
    structs: int
    plan: int
    host: int
    trace: int

    @property
    def total(self) -> int:
        return self.structs + self.plan + self.host + self.trace

    def biggest(self) -> str:
        """The part that dominates, in words."""
        parts = {
            "trace": (self.trace, f"traces of {self.n_traced} run{'s' if self.n_traced != 1 else ''}, "
                                  f"{self.samples} samples x {N_CHANNELS} channels each"),
            "plan": (self.plan, f"the speed plan of {self.capacity} lanes x {path_capacity(self.stations)} "
                                f"path stations ({self.stations} on this path) in {self.fp}"),
            "host": (self.host, f"the validated scene, vehicle and result of {self.n} "
                                f"run{'s' if self.n != 1 else ''}"),
            "structs": (self.structs, f"the vehicle structs of {self.capacity} lanes"),
        }
        return max(parts.values())[1]


def launch_need(n: int, loaded: LoadedScene, fp: str = "f32", *, n_traced: int | None = None,
                samples: int | None = None, stations: int | None = None) -> Need:
    """The memory of launching ``n`` vehicles of this scene in one batch. By default the scene's
    own rules decide which runs are traced (all of them if it has a ``response``, else none) and
    how long the traces are; ``stations`` is the path's (computed from the scene if not given)."""
    n = max(int(n), 1)
    cap = capacity_for(n)
    rb = real_bytes(fp)
    if n_traced is None:
        n_traced = n if traced(loaded) else 0
    if samples is None:
        samples = trace_samples(loaded)
    if stations is None:
        stations = path_stations(loaded)
    pcap = path_capacity(stations)
    structs = cap * (PARAM_WIDTH + STATE_WIDTH + METRIC_WIDTH + MAX_SPLITS) * rb \
        + (4 * pcap + 4 * PATH_PAD) * rb
    plan = cap * pcap * rb
    host = n * (8 * 2 * (PARAM_WIDTH + STATE_WIDTH) + 8 * 2 * (STATE_WIDTH + METRIC_WIDTH) + HOST_OBJECT_BYTES) \
        + stations * 8 * 12  # the track geometry's arrays
    trace = n_traced * samples * N_CHANNELS * 8 * 3
    if n_traced and loaded.scene.track is not None:  # the plans come back to the host for the traced runs
        plan += cap * pcap * rb + n_traced * pcap * 8
    return Need(n, cap, stations, n_traced, samples, fp, int(structs), int(plan), int(host), int(trace))


def launch_bytes(n: int, loaded: LoadedScene, fp: str = "f32", **kw) -> int:
    """Estimated peak memory of launching ``n`` vehicles of this scene in one batch."""
    return launch_need(n, loaded, fp, **kw).total


def runs_need(loaded: Sequence[LoadedScene], traced_runs: Sequence[int] | bool, fp: str = "f32") -> Need:
    """The memory of simulating these loaded runs (``simulation.run_loaded``) with these traced:
    sized as one batch of all of them on the longest path, with the longest trace."""
    n = len(loaded)
    if traced_runs is True:
        tr = set(range(n))
    elif traced_runs is False:
        tr = set()
    else:
        tr = {int(i) for i in traced_runs}
    tr |= {i for i, ls in enumerate(loaded) if traced(ls)}
    steps = max(int(math.ceil(ls.scene.limits.max_time / ls.scene.dt)) + 2 for ls in loaded)
    samples = max((_samples(loaded[i].scene.dt, 0.0, loaded[i].scene.trace_hz, steps) for i in tr), default=0)
    first = loaded[0]
    return launch_need(n, first, fp, n_traced=len(tr), samples=samples, stations=path_stations(first))


def check_fits(need: Need, budget: int, what: str, advice: str) -> None:
    """Raise :class:`ResourceError` naming the size needed and the budget when ``need`` does not fit."""
    if need.total > budget:
        raise ResourceError(f"{what} needs about {fmt_bytes(need.total)} of memory (mostly {need.biggest()}), "
                            f"more than the {fmt_bytes(budget)} this process may use; {advice}")


def _simulate_refusal(n: int) -> tuple[str, str]:
    what = f"simulating {n} run{'s' if n != 1 else ''} in one batch"
    advice = ("simulate fewer at once (a sweep cuts its runs into batches that fit), record fewer traces, "
              "or raise TI_VEHSIM_MEMORY_LIMIT")
    return what, advice


def load_checked(scene, sets: Sequence[Mapping[str, Any]], traced_runs: Sequence[int] | bool,
                 fp: str = "f32", vehicle=None) -> list[LoadedScene]:
    """Load ``scene`` once per override set for ``simulate``, refusing up front (ResourceError, with
    the size needed and the budget) a batch that would not fit in memory: first as if every run
    were like the first (before loading them all: that alone costs memory), then exactly."""
    from ..config.load import load_scene

    budget = budget_bytes()
    what, advice = _simulate_refusal(len(sets))
    first = load_scene(scene, sets[0], vehicle)
    if traced_runs is True:
        n_traced = len(sets)
    elif traced_runs is False:
        n_traced = 0
    else:
        n_traced = len({int(i) for i in traced_runs})
    if traced(first):
        n_traced = len(sets)
    check_fits(launch_need(len(sets), first, fp, n_traced=n_traced), budget, what, advice)
    loaded = [first] + [load_scene(scene, o, vehicle) for o in sets[1:]]
    check_fits(runs_need(loaded, traced_runs, fp), budget, what, advice)
    return loaded


def prepare_checked(scene, sets: Sequence[Mapping[str, Any]], fp: str = "f32", vehicle=None):
    """``load_checked`` for untraced runs, made ready as a sweep's are (``sweep.launch.Preparer``:
    the scene validated once per group of runs, their numbers checked and applied as arrays over
    the lanes): the same refusals, and an invalid run raises the ConfigError its own loading does."""
    from ..config.load import load_scene
    from .launch import Preparer

    budget = budget_bytes()
    what, advice = _simulate_refusal(len(sets))
    first = load_scene(scene, sets[0], vehicle)
    check_fits(launch_need(len(sets), first, fp, n_traced=len(sets) if traced(first) else 0), budget, what, advice)
    prepared = Preparer([scene], vehicle, geometry=True).prepare([(k, 0, ov) for k, ov in enumerate(sets)])
    if prepared.invalid:
        load_scene(scene, sets[min(prepared.invalid)], vehicle)  # raises that run's own error
    check_fits(runs_need(prepared.scenes(), False, fp), budget, what, advice)
    return prepared


# --------------------------------------------------------------------------------------------
# the worst case over a sweep's runs of one scene
# --------------------------------------------------------------------------------------------
def sweep_run_size(loaded: LoadedScene, variants: Sequence[Mapping[str, Any]] | Mapping[str, Any] | None) -> tuple[bool, int]:
    """(traced?, trace samples) of the run of this scene that needs the most, given the values the
    sweep gives ``dt``, ``limits.max_time``, ``trace_hz`` and ``response`` (a list of the distinct
    combinations, or a mapping of their extremes; see ``plan.SIZE_KEYS``)."""
    sc = loaded.scene
    base = {"dt": sc.dt, "limits.max_time": sc.limits.max_time, "trace_hz": sc.trace_hz, "response": sc.response}
    combos = [{}] if not variants else ([variants] if isinstance(variants, Mapping) else list(variants))
    any_traced, steps, every = False, 0, None
    for c in combos:
        v = {**base, **c}
        try:
            dt, t, hz = float(v["dt"]), float(v["limits.max_time"]), float(v["trace_hz"])
            if not (dt > 0 and t > 0 and hz > 0 and math.isfinite(t / dt) and math.isfinite(1.0 / (hz * dt))):
                continue  # not a valid run: it will be an invalid row, not a launch
            s = int(math.ceil(t / dt)) + 2
            e = max(1, int(round(1.0 / (hz * dt))))
        except (TypeError, ValueError, OverflowError, ZeroDivisionError):
            continue
        steps = max(steps, s)
        if v["response"] is not None:
            any_traced = True
            every = e if every is None else min(every, e)
    if not any_traced:
        return False, 0
    return True, int(math.ceil(steps / every)) + 3


# --------------------------------------------------------------------------------------------
# the budget
# --------------------------------------------------------------------------------------------
def parse_bytes(text: str) -> int:
    """``2000000000``, ``2G``, ``3.5MiB`` -> bytes; :class:`ResourceError` for anything else."""
    shown = str(text)
    shown = shown if len(shown) <= 40 else shown[:40] + "..."
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kKmMgGtT]?)(i?[bB])?\s*", str(text)[:200])
    if not m:
        raise ResourceError(f"TI_VEHSIM_MEMORY_LIMIT={shown!r}: expected a number of bytes, e.g. 2000000000 or 2G")
    mult = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}[m.group(2).lower()]
    value = float(m.group(1)) * mult
    if not math.isfinite(value) or value > MAX_BUDGET:
        raise ResourceError(f"TI_VEHSIM_MEMORY_LIMIT={shown!r}: more bytes than any machine has")
    return int(value)


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def available_bytes() -> int:
    """Memory this process can still get: MemAvailable, capped by a cgroup limit if any."""
    avail = None
    text = _read("/proc/meminfo")
    if text:
        for line in text.splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
    limits = []
    mx, cur = _read("/sys/fs/cgroup/memory.max"), _read("/sys/fs/cgroup/memory.current")
    if mx and mx != "max" and cur and mx.isdigit() and cur.isdigit():
        limits.append(int(mx) - int(cur))
    v1, u1 = _read("/sys/fs/cgroup/memory/memory.limit_in_bytes"), _read("/sys/fs/cgroup/memory/memory.usage_in_bytes")
    if v1 and u1 and v1.isdigit() and u1.isdigit() and int(v1) < (1 << 60):
        limits.append(int(v1) - int(u1))
    vals = [v for v in [avail, *limits] if v is not None]
    return max(0, min(vals)) if vals else 4 << 30


def budget_bytes(limit: int | None = None) -> int:
    if limit is not None:
        return int(limit)
    env = os.environ.get("TI_VEHSIM_MEMORY_LIMIT")
    if env:
        return parse_bytes(env)
    return int(available_bytes() * BUDGET_FRACTION)


def fmt_bytes(n: float) -> str:
    for unit, k in (("GiB", 1 << 30), ("MiB", 1 << 20), ("kiB", 1 << 10)):
        if n >= k:
            return f"{n / k:.1f} {unit}"
    return f"{int(n)} B"


class DoesNotFit(Exception):
    pass


def fit_chunk(requested: int, loaded: LoadedScene, budget: int, fp: str = "f32", **kw) -> int:
    """The largest chunk <= requested whose launch fits ``budget`` (preferring round sizes, BUCKETS,
    then the largest that fits below 64); raises :class:`DoesNotFit` (with the sizes) if not even
    one run fits. ``kw`` as :func:`launch_need` (``samples``, ``stations``; ``traced``: bool)."""
    is_traced = kw.pop("traced", traced(loaded))
    kw.setdefault("stations", path_stations(loaded))

    def need(n: int) -> Need:
        return launch_need(n, loaded, fp, n_traced=n if is_traced else 0, **kw)

    if need(requested).total <= budget:
        return requested
    for b in BUCKETS:
        if b < requested and need(b).total <= budget:
            return b
    lo, hi = 0, min(requested, 63)  # below the smallest size the estimate grows linearly: bisect
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if need(mid).total <= budget:
            lo = mid
        else:
            hi = mid - 1
    if lo >= 1:
        return lo
    one = need(1)
    what = f" (mostly {one.biggest()}"
    if is_traced:
        k = one.samples
        why = f"records for its '{loaded.scene.response}' metrics" if loaded.scene.response else "records"
        what += (f"; its trace, which scene '{loaded.scene.name}' {why}, is {k} samples x {N_CHANNELS} "
                 f"channels = {fmt_bytes(k * N_CHANNELS * 8)}")
    what += ")"
    raise DoesNotFit(f"one run of scene '{loaded.scene.name}' needs about {fmt_bytes(one.total)}{what}, more than "
                     f"the {fmt_bytes(budget)} of memory available to this sweep; shorten limits.max_time, lower "
                     "trace_hz, or raise TI_VEHSIM_MEMORY_LIMIT")
