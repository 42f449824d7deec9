"""Running a sweep: expand, cut into chunks that fill the batch kernel, run (here or on Dask), store.

``ti-vehsim sweep SWEEP.yaml --out DIR [--resume] [--scheduler ADDR] [--chunk N] [--limit N]``
and :func:`run_sweep` in Python (returns the results table).

* Runs of one scene go into chunks of ``--chunk`` (default ``chunk:`` in the YAML, else 4096)
  vehicles, one kernel batch each; a chunk whose estimated memory does not fit is cut to a
  smaller size (and a run whose trace alone would not fit is refused, with the size it needs).
* Every run is validated when its chunk is loaded; one that fails (a factor value out of range,
  a derived value or constraint that fails) becomes a row with status ``invalid`` and the
  message, and the rest of the chunk runs.
* Writes are chunk-atomic (:mod:`ti_vehsim.sweep.store`); ``--resume`` re-reads the chunk files and
  runs only the runs in none of them. It refuses when the sweep file, a scene or vehicle file, or
  the expanded design changed since the sweep started.
* Ctrl-C stops after the current kernel launch returns, keeps every finished chunk and prints the
  command that resumes.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import gc
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from .. import __version__
from ..config.load import ConfigError, load_scene
from .plan import Plan, expand
from .resources import DoesNotFit, budget_bytes, fit_chunk, fmt_bytes, launch_bytes
from .spec import DEFAULT_CHUNK, Sweep, SweepError, load_sweep_file
from .store import Store
from .worker import run_chunk

FORMAT = 1


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def git_revision() -> str | None:
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev or None


def machine() -> dict[str, Any]:
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem = int(line.split()[1]) * 1024
    except OSError:
        pass
    return {"hostname": platform.node(), "platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "memory_bytes": mem}


@contextlib.contextmanager
def _defer_sigint():
    """Hold Ctrl-C while a file is being put in place (the write itself is atomic anyway)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list = []
    try:
        old = signal.signal(signal.SIGINT, lambda s, f: got.append(s))
    except ValueError:  # not the main interpreter thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if got:
            raise KeyboardInterrupt


@contextlib.contextmanager
def _gc_paused():
    """No cyclic garbage collection while a chunk's runs are validated: the thousands of small
    objects each run allocates kept triggering full collections over everything the process holds
    (Taichi, pandas): 10 000 runs validated in 2.04 s instead of 2.86 s. Memory is
    freed by reference counting meanwhile; collection resumes after the chunk."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


class _Runner:
    def __init__(self, sweep: Sweep, plan: Plan, store: Store, manifest: dict, arch: str, fp: str,
                 log: Callable[[str], None], bar, on_chunk) -> None:
        self.sweep, self.plan, self.store, self.manifest = sweep, plan, store, manifest
        self.arch, self.fp, self.log, self.bar, self.on_chunk = arch, fp, log, bar, on_chunk
        self.metrics = sweep.metrics
        self.t = manifest["timings"]
        self.done = manifest["runs_done"]

    # --- one chunk ---------------------------------------------------------------------------
    def prepare(self, cid: int, ids: list[int]):
        t = time.perf_counter()
        loaded, pos, invalid = [], [], {}
        files = self.sweep.scene_files
        with _gc_paused():
            for k, rid in enumerate(ids):
                if rid in self.plan.invalid:
                    invalid[k] = self.plan.invalid[rid]
                    continue
                try:
                    ls = load_scene(files[int(self.plan.scene_index[rid])], self.plan.overrides[rid])
                except ConfigError as exc:
                    invalid[k] = _one_line(exc)
                    continue
                loaded.append(ls)
                pos.append(k)
        self.t["validate_s"] += time.perf_counter() - t
        return loaded, pos, invalid

    def finish(self, cid: int, ids: list[int], prep, result: dict) -> None:
        t = time.perf_counter()
        _, pos, invalid = prep
        n = len(ids)
        frame = self.plan.table.iloc[ids].reset_index(drop=True)
        M = np.full((n, len(self.metrics)), np.nan)
        status = np.array(["invalid"] * n, dtype=object)
        message = np.array([""] * n, dtype=object)
        for k, msg in invalid.items():
            message[k] = msg
        if pos:
            M[pos] = result["metrics"]
            status[pos] = result["status"]
            message[pos] = result["message"]
        for j, m in enumerate(self.metrics):
            frame[m] = M[:, j]
        frame["status"] = status
        frame["message"] = message
        with _defer_sigint():
            path = self.store.write_chunk(cid, frame)
            self.t["kernel_s"] += float(result.get("kernel_s", 0.0))
            self.done += n
            counts = self.manifest["status_counts"]
            for s in status:
                counts[s] = counts.get(s, 0) + 1
            self.manifest["chunks_done"].append({"id": cid, "file": f"chunks/{path.name}", "n": n,
                                                 "scene": str(frame["scene"].iloc[0]),
                                                 "pid": result.get("pid")})
            self.manifest["runs_done"] = self.done
            self.t["write_s"] += time.perf_counter() - t
            self.store.write_manifest(self.manifest)
        if self.bar is not None:
            self.bar.n = self.done
            self.bar.refresh()
        if self.on_chunk is not None:
            self.on_chunk({"chunk_id": cid, "n": n, "runs_done": self.done, "frame": frame})

    # --- executors ---------------------------------------------------------------------------
    def run_local(self, chunks: list[tuple[int, list[int]]]) -> None:
        for cid, ids in chunks:
            prep = self.prepare(cid, ids)
            base = self.done + len(prep[2])
            cb = None
            if self.bar is not None:
                def cb(done, total, _b=base, _top=self.done + len(ids), _bar=self.bar):
                    v = min(_b + done, _top)
                    if v > _bar.n:
                        _bar.n = v
                        _bar.refresh()
            result = run_chunk(cid, prep[0], self.metrics, self.arch, self.fp, on_progress=cb)
            self.finish(cid, ids, prep, result)

    def run_dask(self, scheduler: str, chunks: list[tuple[int, list[int]]]) -> None:
        from . import distributed

        with distributed.connect(scheduler) as client:
            self.log(f"dask: {len(client.scheduler_info().get('workers', {}))} workers at {client.scheduler.address}")
            distributed.run_chunks(client, chunks, self.prepare, self.finish, self.metrics, self.arch, self.fp)


def _chunk_sizes(sweep: Sweep, plan: Plan, requested: int, fp: str, budget: int,
                 log: Callable[[str], None]) -> dict[str, dict]:
    """Vehicles per launch for each scene: the request, cut where the memory estimate does not fit."""
    sizes: dict[str, dict] = {}
    for s, base in enumerate(sweep.bases):
        n_scene = int(np.count_nonzero(plan.scene_index == s))
        want = max(1, min(requested, n_scene))
        try:
            size = fit_chunk(want, base, budget, fp)
        except DoesNotFit as exc:
            raise SweepError(str(exc)) from None
        if size < want:
            log(f"memory: scene '{base.scene.name}': chunk cut from {want} to {size} vehicles "
                f"({fmt_bytes(launch_bytes(want, base, fp))} estimated per launch, {fmt_bytes(budget)} available)")
        sizes[base.scene.name] = {"chunk": size, "requested": want, "estimated_bytes": launch_bytes(size, base, fp)}
    return sizes


def _cut(sweep: Sweep, plan: Plan, done: set[int], sizes: dict[str, dict], next_id: int) -> list[tuple[int, list[int]]]:
    """The runs in no stored chunk, scene by scene in run_id order, cut into chunks."""
    chunks: list[tuple[int, list[int]]] = []
    for s, base in enumerate(sweep.bases):
        size = sizes[base.scene.name]["chunk"]
        ids = [int(i) for i in np.nonzero(plan.scene_index == s)[0] if int(i) not in done]
        for k in range(0, len(ids), size):
            chunks.append((next_id, ids[k:k + size]))
            next_id += 1
    return chunks


def _check_resume(old: dict, sweep: Sweep, plan: Plan, arch: str | None, fp: str | None, limit) -> None:
    where = "--resume"
    if old.get("format") != FORMAT:
        raise SweepError(f"{where}: the folder was written by another store format ({old.get('format')})")
    if old.get("sweep_hash") != sweep.hash:
        raise SweepError(f"{where}: {sweep.file} changed since this sweep started (its hash differs from the "
                         "manifest's); resuming would mix two sweeps: start it in a new --out folder")
    changed = [f for f, h in (old.get("input_hashes") or {}).items() if sweep.input_hashes.get(f) not in (None, h)]
    missing = [f for f in (old.get("input_hashes") or {}) if f not in sweep.input_hashes]
    if changed or missing:
        raise SweepError(f"{where}: {', '.join(changed + missing)} changed since this sweep started; "
                         "start it in a new --out folder")
    if arch is not None and arch != old.get("arch"):
        raise SweepError(f"{where}: the sweep was started with --arch {old.get('arch')}, not {arch}")
    if fp is not None and fp != old.get("fp"):
        raise SweepError(f"{where}: the sweep was started with --fp {old.get('fp')}, not {fp}")
    if limit is not None and limit != old.get("limit"):
        raise SweepError(f"{where}: the sweep was started with --limit {old.get('limit')}, not {limit}")
    if old.get("plan_hash") != plan.hash:
        raise SweepError(f"{where}: the design expands to different runs than when the sweep started "
                         "(another version of ti_vehsim, scipy or SALib?); start it in a new --out folder")


def _scene_dump(scene) -> dict:
    fields = type(scene).model_fields
    out = scene.model_dump(exclude={"track"} if "track" in fields else None)
    track = getattr(scene, "track", None)
    if track is not None:
        out["track"] = getattr(track, "name", str(type(track).__name__))
    return out


def _manifest(sweep: Sweep, plan: Plan, arch: str, fp: str, limit, requested: int, sizes, scheduler) -> dict:
    spec = sweep.spec
    design = {"method": spec.design.method, "n": plan.n_points, "seed": spec.design.seed,
              "scramble": spec.design.scramble}
    if spec.design.method == "saltelli":
        design["calc_second_order"] = True if spec.design.calc_second_order is None else spec.design.calc_second_order
    if spec.design.method == "one_at_a_time":
        design["n_levels"] = spec.design.n_levels
    return {
        "format": FORMAT,
        "name": spec.name,
        "sweep": sweep.raw,
        "sweep_file": str(sweep.file),
        "sweep_hash": sweep.hash,
        "input_hashes": sweep.input_hashes,
        "plan_hash": plan.hash,
        "factors": [f.info() for f in sweep.factors],
        "derived": [{"path": p, "expr": e.text} for p, e in sweep.derived],
        "constraints": [msg for _, msg in sweep.constraints],
        "design": design,
        "replicates": spec.replicates.model_dump(),
        "scenes": sweep.scene_names,
        "scene_files": [str(p) for p in sweep.scene_files],
        "base_vehicles": {b.scene.name: b.vehicle.model_dump() for b in sweep.bases},
        "base_scenes": {b.scene.name: _scene_dump(b.scene) for b in sweep.bases},
        "metrics": list(sweep.metrics),
        "n_runs": plan.n_runs,
        "n_runs_design": plan.n_design_runs,
        "limit": limit,
        "chunk_request": requested,
        "chunk_sizes": sizes,
        "chunks_done": [],
        "runs_done": 0,
        "status_counts": {},
        "started": _now(),
        "finished": None,
        "wall_time_s": 0.0,
        "sessions": [],
        "timings": {"expand_s": 0.0, "validate_s": 0.0, "kernel_s": 0.0, "write_s": 0.0, "assemble_s": 0.0},
        "version": __version__,
        "git_revision": git_revision(),
        "machine": machine(),
        "arch": arch,
        "fp": fp,
        "scheduler": scheduler,
        "notes": [],
    }


def run_sweep(path: str | Path, out: str | Path, *, resume: bool = False, scheduler: str | None = None,
              chunk: int | None = None, limit: int | None = None, arch: str | None = None,
              fp: str | None = None, quiet: bool = True, memory_limit: int | None = None,
              on_chunk: Callable[[dict], None] | None = None,
              log: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run (or with ``resume=True`` finish) the sweep ``path`` into the folder ``out`` and return its
    results table (one row per run, as ``out/results.parquet``). ``quiet=False`` shows a progress bar
    on stderr. ``memory_limit`` (bytes) overrides the memory budget; ``on_chunk`` is called after
    each chunk is stored."""
    t_session = time.perf_counter()
    if log is None:
        log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr))
    if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
        raise SweepError(f"--chunk {chunk}: expected a positive number of vehicles")
    if limit is not None and (not isinstance(limit, int) or limit < 1):
        raise SweepError(f"--limit {limit}: expected a positive number of runs")
    t = time.perf_counter()
    sweep = load_sweep_file(path)
    spec = sweep.spec
    store = Store(out)
    old = store.read_manifest()
    if resume:
        if old is None:
            raise SweepError(f"--resume: {out} holds no sweep (no manifest.json); start it without --resume")
        if limit is None:
            limit = old.get("limit")
    else:
        if old is not None:
            raise SweepError(f"--out {out} already holds sweep '{old.get('name')}' ({old.get('runs_done', 0)} of "
                             f"{old.get('n_runs')} runs done); add --resume to finish it, or choose another folder")
        if store.chunks.is_dir() and any(store.chunks.glob("chunk_*.parquet")):
            raise SweepError(f"--out {out} holds chunk files but no manifest; choose another folder")
    plan = expand(sweep, limit)
    t_expand = time.perf_counter() - t
    if resume:
        _check_resume(old, sweep, plan, arch, fp, limit)
        arch, fp = old["arch"], old["fp"]
    else:
        arch = arch or spec.arch or "cpu"
        fp = fp or spec.fp or "f32"
    if scheduler is None and spec.dask is not None:
        scheduler = spec.dask.scheduler
    requested = chunk or spec.chunk or (old or {}).get("chunk_request") or DEFAULT_CHUNK

    budget = budget_bytes(memory_limit)
    sizes = _chunk_sizes(sweep, plan, requested, fp, budget, log)  # refuses what cannot fit, before any file
    n_cols = len(plan.table.columns) + len(sweep.metrics) + 2
    store.prepare(need_bytes=int(plan.n_runs * (n_cols * 8 + 160) * 3) + (1 << 20))
    with store.lock():
        return _session(sweep, plan, store, out, resume, arch, fp, limit, scheduler, requested, sizes, quiet,
                        log, on_chunk, t_session, t_expand)


def _session(sweep, plan, store, out, resume, arch, fp, limit, scheduler, requested, sizes, quiet, log,
             on_chunk, t_session, t_expand) -> pd.DataFrame:
    """The part of a sweep that holds the folder's lock: what is done, run the rest, assemble."""
    spec = sweep.spec
    old = store.read_manifest()  # again, under the lock
    if resume:
        if old is None:
            raise SweepError(f"--resume: {out} holds no sweep (no manifest.json); start it without --resume")
        _check_resume(old, sweep, plan, arch, fp, limit)
    elif old is not None:
        raise SweepError(f"--out {out} already holds sweep '{old.get('name')}'; add --resume to finish it, "
                         "or choose another folder")
    done_frames: dict[int, pd.DataFrame] = {}
    notes: list[str] = []
    if resume:
        store.clean_temporaries()
        done_frames, notes = store.read_chunks(plan.n_runs)
    done_ids: set[int] = set()
    for df in done_frames.values():
        done_ids.update(int(i) for i in df["run_id"].tolist())
    next_id = max(done_frames) + 1 if done_frames else 0
    chunks = _cut(sweep, plan, done_ids, sizes, next_id)

    if resume:
        manifest = old
        manifest["chunk_sizes"] = sizes
        manifest["chunks_done"] = [c for c in manifest.get("chunks_done", []) if c.get("id") in done_frames]
        listed = {c["id"] for c in manifest["chunks_done"]}
        for cid in sorted(set(done_frames) - listed):  # written, then killed before the manifest update
            df = done_frames[cid]
            manifest["chunks_done"].append({"id": cid, "file": f"chunks/{store.chunk_path(cid).name}",
                                            "n": len(df), "scene": str(df["scene"].iloc[0]), "pid": None})
        counts: dict[str, int] = {}
        for df in done_frames.values():
            for s, k in df["status"].value_counts().items():
                counts[str(s)] = counts.get(str(s), 0) + int(k)
        manifest["status_counts"] = counts
        manifest["runs_done"] = len(done_ids)
        manifest["notes"] = list(manifest.get("notes", [])) + notes
        for n in notes:
            log(n)
    else:
        manifest = _manifest(sweep, plan, arch, fp, limit, requested, sizes, scheduler)
    manifest["timings"]["expand_s"] += t_expand
    session = {"started": _now(), "resume": resume, "runs_before": len(done_ids), "scheduler": scheduler,
               "pid": os.getpid()}
    manifest["sessions"].append(session)
    manifest["finished"] = None
    store.write_manifest(manifest)

    n_left = sum(len(ids) for _, ids in chunks)
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=plan.n_runs, initial=len(done_ids), unit="run", desc=spec.name, file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.05)
        if resume:
            log(f"resuming: {len(done_ids)} of {plan.n_runs} runs are done, {n_left} to go")
    runner = _Runner(sweep, plan, store, manifest, arch, fp, log, bar, on_chunk)

    def close_session(interrupted: bool) -> None:
        wall = time.perf_counter() - t_session
        session.update(ended=_now(), wall_time_s=wall, runs_after=runner.done, interrupted=interrupted)
        manifest["wall_time_s"] = float(manifest.get("wall_time_s", 0.0)) + wall
        store.write_manifest(manifest)

    try:
        if chunks:
            if scheduler:
                runner.run_dask(scheduler, chunks)
            else:
                runner.run_local(chunks)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        with _defer_sigint():
            close_session(True)
        cmd = f"ti-vehsim sweep {sweep.file} --out {out} --resume"
        print(f"\ninterrupted: {runner.done} of {plan.n_runs} runs are saved in {out} "
              f"({len(manifest['chunks_done'])} chunks); finish the sweep with:\n  {cmd}", file=sys.stderr)
        raise
    finally:
        if bar is not None:
            bar.close()

    t = time.perf_counter()
    frames, _ = store.read_chunks(plan.n_runs)
    results = _assemble(frames, plan)
    with _defer_sigint():
        store.write_results(results)
        manifest["timings"]["assemble_s"] += time.perf_counter() - t
        manifest["finished"] = _now()
        manifest["status_counts"] = {str(k): int(v) for k, v in results["status"].value_counts().items()}
        close_session(False)
    return results


def _assemble(frames: dict[int, pd.DataFrame], plan: Plan) -> pd.DataFrame:
    if not frames:
        raise SweepError("no chunk of this sweep is stored")
    df = pd.concat([frames[k] for k in sorted(frames)], ignore_index=True)
    df = df.sort_values("run_id", kind="mergesort").reset_index(drop=True)
    ids = df["run_id"].to_numpy()
    if len(ids) != plan.n_runs or not np.array_equal(ids, np.arange(plan.n_runs)):
        have = set(ids.tolist())
        missing = [i for i in range(plan.n_runs) if i not in have][:10]
        raise SweepError(f"the store holds {len(ids)} rows for {plan.n_runs} runs (missing e.g. {missing}); "
                         "run again with --resume")
    return df


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------
def main(args) -> int:
    t = time.perf_counter()
    try:
        df = run_sweep(args.sweep, args.out, resume=bool(args.resume), scheduler=args.scheduler, chunk=args.chunk,
                       limit=args.limit, arch=args.arch, fp=args.fp, quiet=bool(args.quiet),
                       log=lambda msg: print(msg, file=sys.stderr))
    except KeyboardInterrupt:
        return 130
    wall = time.perf_counter() - t
    counts = df["status"].value_counts()
    parts = ", ".join(f"{k} {int(v)}" for k, v in counts.items())
    rate = len(df) / wall if wall > 0 else math.inf
    print(f"{len(df)} runs ({parts}) in {wall:.1f} s ({rate:.0f} runs/s) -> {Path(args.out) / 'results.parquet'}")
    bad = df[df["status"] != "ok"]
    if len(bad) and not args.quiet:
        for msg, k in bad["message"].value_counts().head(5).items():
            print(f"  {int(k)} x {bad['status'][bad['message'] == msg].iloc[0]}: {msg}", file=sys.stderr)
    return 0
