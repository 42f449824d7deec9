"""Running a sweep: expand, cut into chunks that fill the batch kernel, run (here or on Dask), store.

``ti-vehsim sweep SWEEP.yaml --out DIR [--resume] [--scheduler ADDR] [--chunk N] [--limit N]``
and :func:`run_sweep` in Python (returns the results table).

* The plan is expanded a block of runs at a time (:mod:`ti_vehsim.sweep.plan`), so memory stays
  bounded by the chunk, not the design: runs of one scene in a block go into chunks of ``--chunk``
  (default ``chunk:`` in the YAML, else 4096) vehicles, one kernel batch each. A chunk whose
  estimated memory does not fit is cut to a smaller size, sized for the run that needs the most
  (factors may lengthen traces); a run that alone would not fit is refused, with the size it needs.
* Every run is validated when its chunk is prepared (:mod:`ti_vehsim.sweep.launch`: the base scene
  once, then each run's numbers checked and applied to the parameter arrays of the whole chunk);
  one that fails (a factor value out of range, a derived value or constraint that fails) becomes
  a row with status ``invalid`` and the message its full validation gives, and the rest of the
  chunk runs.
* Writes are chunk-atomic and checked (:mod:`ti_vehsim.sweep.store`): ``--resume`` checks every
  chunk file against the manifest, sets aside what fails and runs only the runs in no sound chunk.
  It refuses when the sweep file, a scene, vehicle, track or track CSV file, or the expanded design
  changed since the sweep started; a sweep also stops when one of them changes while it runs.
* A full disk stops the sweep with one message; every chunk stored before is kept and resuming
  after space is freed finishes it. Ctrl-C stops after the current kernel launch returns, keeps
  every finished chunk and prints the command that resumes.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pandas as pd

from .. import __version__
from ..config.load import ConfigError
from .base import no_cycle_collection
from .launch import Preparer
from .plan import STANDARD, Plan, Runs
from .resources import DoesNotFit, ResourceError, budget_bytes, fit_chunk, fmt_bytes, launch_need, path_stations, \
    runs_need, sweep_run_size
from .spec import DEFAULT_CHUNK, Sweep, SweepError, file_hash, load_sweep_file
from .store import CHECKSUM, CLI, PYTHON, Store, StoreWarning, StoreWriteError, Words, atomic_write_bytes, parquet_bytes
from .worker import run_chunk

FORMAT = 1
MAX_REPAIRS = 3  # rounds of "check, set aside, run again" before assembly gives up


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


@dataclass
class Chunk:
    """One kernel launch: the runs ``ids`` (all of one scene) of the expanded block ``runs``."""
    id: int
    ids: list[int]
    runs: Runs

    def k(self, rid: int) -> int:
        return rid - self.runs.start


class _Inputs:
    """The sweep's input files, watched while it runs: a file whose size or time stamp changes is
    hashed again, and a changed hash stops the sweep before the runs loaded from it are stored."""

    def __init__(self, sweep: Sweep, hashes: dict[str, str], sweep_hash: str) -> None:
        self.files = {**{k: Path(p) for k, p in sweep.input_paths.items()}, str(sweep.file): Path(sweep.file)}
        self.hashes = {**hashes, str(sweep.file): sweep_hash}
        self.stats = {k: self._stat(p) for k, p in self.files.items()}

    @staticmethod
    def _stat(p: Path):
        try:
            st = p.stat()
        except OSError:
            return None
        return (st.st_size, st.st_mtime_ns, st.st_ino)

    def changed(self) -> str | None:
        for k, p in self.files.items():
            st = self._stat(p)
            if st == self.stats[k]:
                continue
            try:
                h = file_hash(p)
            except OSError:
                return k
            if h != self.hashes.get(k, h):
                return k
            self.stats[k] = st
        return None


class _Runner:
    def __init__(self, sweep: Sweep, plan: Plan, store: Store, manifest: dict, arch: str, fp: str,
                 log: Callable[[str], None], bar, on_chunk, inputs: _Inputs, budget: int, words: Words) -> None:
        self.sweep, self.plan, self.store, self.manifest = sweep, plan, store, manifest
        self.arch, self.fp, self.log, self.bar, self.on_chunk = arch, fp, log, bar, on_chunk
        self.inputs, self.budget, self.words = inputs, budget, words
        self.preparer = Preparer(sweep.scene_files)
        self.metrics = sweep.metrics
        self.t = manifest["timings"]
        self.done = manifest["runs_done"]

    # --- one chunk ---------------------------------------------------------------------------
    def prepare(self, chunk: Chunk):
        t = time.perf_counter()
        runs = chunk.runs
        invalid = {}
        todo = []
        with no_cycle_collection():
            for k, rid in enumerate(chunk.ids):
                if rid in runs.problems:
                    invalid[k] = runs.problems[rid]
                    continue
                j = chunk.k(rid)
                todo.append((k, runs.scene[j], runs.overrides[j]))
            prepared = self.preparer.prepare(todo)
        invalid.update(prepared.invalid)
        self.t["validate_s"] += time.perf_counter() - t
        which = self.inputs.changed()
        if which is not None:
            raise SweepError(f"{which} changed while the sweep ran; the {self.done} runs stored before are kept "
                             f"(none loaded from the changed file): put it back and {self.words.run_again}, "
                             f"or start the sweep in a new {self.words.out} folder")
        scenes = prepared.scenes()
        if scenes:  # the estimate before the sweep covers every run; this checks the actual scenes
            try:
                need = runs_need(scenes, False, self.fp)
            except (ValueError, ArithmeticError):
                need = None
            if need is not None and need.total > self.budget:
                raise ResourceError(f"chunk {chunk.id} ({len(scenes)} runs of scene "
                                    f"'{scenes[0].scene.name}') needs about {fmt_bytes(need.total)} of memory (mostly "
                                    f"{need.biggest()}), more than the {fmt_bytes(self.budget)} available; the "
                                    f"{self.done} runs stored are kept: {self.words.run_again} with a smaller "
                                    f"{self.words.chunk}, or raise TI_VEHSIM_MEMORY_LIMIT")
        return prepared, prepared.order, invalid

    def finish(self, chunk: Chunk, prep, result: dict) -> None:
        t = time.perf_counter()
        _, pos, invalid = prep
        ids = chunk.ids
        n = len(ids)
        frame = self.plan.frame(chunk.runs, ids)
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
        data = parquet_bytes(frame)
        rec = self.store.chunk_record(chunk.id, frame, data)
        rec["pid"] = result.get("pid")
        with _defer_sigint():
            # the manifest names the chunk (and its checksum) first, then the file is put in place
            self.manifest["chunks_done"].append(rec)
            self.manifest["runs_done"] = self.done + n
            counts = self.manifest["status_counts"]
            for s in status:
                counts[s] = counts.get(s, 0) + 1
            try:
                self.store.write_manifest(self.manifest)
                self.store.put_chunk(chunk.id, data)
            except StoreWriteError:
                self.manifest["chunks_done"].pop()
                self.manifest["runs_done"] = self.done
                for s in status:
                    counts[s] -= 1
                raise
            self.done += n
            self.t["kernel_s"] += float(result.get("kernel_s", 0.0))
            self.t["write_s"] += time.perf_counter() - t
        if self.bar is not None:
            self.bar.n = self.done
            self.bar.refresh()
        if self.on_chunk is not None:
            self.on_chunk({"chunk_id": chunk.id, "n": n, "runs_done": self.done, "frame": frame})

    # --- executors ---------------------------------------------------------------------------
    def run_local(self, chunks: Iterator[Chunk]) -> None:
        for chunk in chunks:
            prep = self.prepare(chunk)
            base = self.done + len(prep[2])
            cb = None
            if self.bar is not None:
                def cb(done, total, _b=base, _top=self.done + len(chunk.ids), _bar=self.bar):
                    v = min(_b + done, _top)
                    if v > _bar.n:
                        _bar.n = v
                        _bar.refresh()
            result = run_chunk(chunk.id, prep[0], self.metrics, self.arch, self.fp, on_progress=cb)
            self.finish(chunk, prep, result)

    def run_dask(self, scheduler: str, chunks: Iterator[Chunk]) -> None:
        from . import distributed

        with distributed.connect(scheduler, self.words) as client:
            self.log(f"dask: {len(client.scheduler_info().get('workers', {}))} workers at {client.scheduler.address}")
            distributed.run_chunks(client, chunks, self.prepare, self.finish, self.metrics, self.arch, self.fp,
                                   self.words)


def _chunk_sizes(sweep: Sweep, plan: Plan, requested: int, fp: str, budget: int,
                 log: Callable[[str], None]) -> dict[str, dict]:
    """Vehicles per launch for each scene: the request, cut where the memory estimate of the run
    that needs the most (longest trace) does not fit."""
    sizes: dict[str, dict] = {}
    variants = plan.summary.size_variants
    for s, base in enumerate(sweep.bases):
        want = max(1, min(requested, plan.scene_count(s)))
        is_traced, samples = sweep_run_size(base, variants[s])
        kw = {"samples": samples, "stations": path_stations(base)}
        try:
            size = fit_chunk(want, base, budget, fp, traced=is_traced, **kw)
        except DoesNotFit as exc:
            raise ResourceError(str(exc)) from None
        est = launch_need(size, base, fp, n_traced=size if is_traced else 0, **kw).total
        if size < want:
            full = launch_need(want, base, fp, n_traced=want if is_traced else 0, **kw).total
            log(f"memory: scene '{base.scene.name}': chunk cut from {want} to {size} vehicles "
                f"({fmt_bytes(full)} estimated per launch, {fmt_bytes(budget)} available)")
        sizes[base.scene.name] = {"chunk": size, "requested": want, "estimated_bytes": est}
    return sizes


def _chunks(sweep: Sweep, plan: Plan, done: np.ndarray, sizes: dict[str, dict], next_id: int) -> Iterator[Chunk]:
    """The runs in no stored chunk, a block of runs at a time in run_id order, each block's runs of
    one scene cut into chunks. Blocks hold ``largest chunk x scenes`` runs, so a chunk is full except
    at the end of the plan."""
    S = plan.S
    names = sweep.scene_names
    block = max(sizes[n]["chunk"] for n in names) * S
    cid = next_id
    for a in range(0, plan.n_runs, block):
        b = min(a + block, plan.n_runs)
        if done[a:b].all():
            continue
        runs = plan.runs(a, b)
        todo = np.nonzero(~done[a:b])[0] + a
        for s in range(S):
            ids = [int(i) for i in todo[todo % S == s]]
            size = sizes[names[s]]["chunk"]
            for k in range(0, len(ids), size):
                yield Chunk(cid, ids[k:k + size], runs)
                cid += 1


def _check_resume(old: dict, sweep: Sweep, plan: Plan, arch: str | None, fp: str | None, limit,
                  words: Words) -> None:
    where = words.resume
    out = words.out
    if old.get("format") != FORMAT:
        raise SweepError(f"{where}: the folder was written by another store format ({old.get('format')})")
    if old.get("sweep_hash") != sweep.hash:
        raise SweepError(f"{where}: {sweep.file} changed since this sweep started (its hash differs from the "
                         f"manifest's); resuming would mix two sweeps: put it back, or start it in a new {out} folder")
    recorded = old.get("input_hashes") or {}
    changed = [f for f, h in recorded.items() if sweep.input_hashes.get(f) not in (None, h)]
    missing = [f for f in recorded if f not in sweep.input_hashes]
    if changed or missing:
        raise SweepError(f"{where}: {', '.join(changed + missing)} changed since this sweep started; "
                         f"put {'it' if len(changed + missing) == 1 else 'them'} back, or start the sweep in a new "
                         f"{out} folder")

    for option, now in (("arch", arch), ("fp", fp), ("limit", limit)):
        if now is not None and now != old.get(option):
            raise SweepError(f"{where}: the sweep was started with {words.given(option, old.get(option))}, "
                             f"not {words.given(option, now)}")
    if old.get("plan_hash") != plan.hash:
        raise SweepError(f"{where}: the design expands to different runs than when the sweep started "
                         f"(another version of ti_vehsim, scipy or SALib?); start it in a new {out} folder")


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
        "chunk_checksums": CHECKSUM,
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
        "results": None,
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
        "step_notes": sweep.step_notes(),
    }


def run_sweep(path: str | Path, out: str | Path, *, resume: bool = False, scheduler: str | None = None,
              chunk: int | None = None, limit: int | None = None, arch: str | None = None,
              fp: str | None = None, quiet: bool = True, memory_limit: int | None = None,
              on_chunk: Callable[[dict], None] | None = None,
              log: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run (or with ``resume=True`` finish) the sweep ``path`` into the folder ``out`` and return its
    results table (one row per run, as ``out/results.parquet``). ``quiet=False`` shows a progress bar
    on stderr. ``memory_limit`` (bytes) overrides the memory budget; ``on_chunk`` is called after
    each chunk is stored. Errors are :class:`~ti_vehsim.sweep.spec.SweepError` (a ``ConfigError``)."""
    _run(path, out, resume=resume, scheduler=scheduler, chunk=chunk, limit=limit, arch=arch, fp=fp, quiet=quiet,
         memory_limit=memory_limit, on_chunk=on_chunk, log=log, words=PYTHON)
    return pd.read_parquet(Path(out) / "results.parquet")


def _run(path, out, *, resume, scheduler, chunk, limit, arch, fp, quiet, memory_limit, on_chunk, log,
         words: Words) -> dict:
    """The sweep, for :func:`run_sweep` and the command line; returns the final manifest."""
    t_session = time.perf_counter()
    if log is None:
        log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr))
    if chunk is not None and (not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1):
        raise SweepError(f"{words.given('chunk', chunk)}: expected a positive number of vehicles")
    if limit is not None and (not isinstance(limit, int) or isinstance(limit, bool) or limit < 1):
        raise SweepError(f"{words.given('limit', limit)}: expected a positive number of runs")
    t = time.perf_counter()
    sweep = load_sweep_file(path)
    spec = sweep.spec
    store = Store(out, words)
    old = store.read_manifest()
    if resume:
        if old is None:
            raise SweepError(f"{words.resume}: {out} holds no sweep (no manifest.json); start it without "
                             f"{words.resume}")
        if limit is None:
            limit = old.get("limit")
    else:
        if old is not None:
            raise SweepError(f"{words.out} {out} already holds sweep '{old.get('name')}' ({old.get('runs_done', 0)} "
                             f"of {old.get('n_runs')} runs done); add {words.resume} to finish it, or choose another "
                             "folder")
        if store.chunks.is_dir() and any(store.chunks.glob("chunk_*.parquet")):
            raise SweepError(f"{words.out} {out} holds chunk files but no manifest; choose another folder")
    plan = Plan(sweep, limit)
    plan.summary  # the pass over every run: the plan's hash, column types, memory of the largest run
    t_expand = time.perf_counter() - t
    if resume:
        _check_resume(old, sweep, plan, arch, fp, limit, words)
        arch, fp = old["arch"], old["fp"]
    else:
        arch = arch or spec.arch or "cpu"
        fp = fp or spec.fp or "f32"
    if scheduler is None and spec.dask is not None:
        scheduler = spec.dask.scheduler
    requested = chunk or spec.chunk or (old or {}).get("chunk_request") or DEFAULT_CHUNK

    budget = budget_bytes(memory_limit)
    sizes = _chunk_sizes(sweep, plan, requested, fp, budget, log)  # refuses what cannot fit, before any file
    n_cols = len(STANDARD) + len(plan.factor_columns) + len(plan.derived_columns) + len(sweep.metrics) + 2
    store.prepare(need_bytes=int(plan.n_runs * (n_cols * 8 + 160) * 3) + (1 << 20))
    with store.lock():
        return _session(sweep, plan, store, out, resume, arch, fp, limit, scheduler, requested, sizes, quiet,
                        log, on_chunk, t_session, t_expand, budget, words)


def _columns(sweep: Sweep, plan: Plan) -> list[str]:
    return list(STANDARD) + plan.factor_columns + plan.derived_columns + list(sweep.metrics) + ["status", "message"]


def _session(sweep, plan, store, out, resume, arch, fp, limit, scheduler, requested, sizes, quiet, log,
             on_chunk, t_session, t_expand, budget, words: Words) -> dict:
    """The part of a sweep that holds the folder's lock: check what is stored, run the rest, assemble."""
    spec = sweep.spec
    old = store.read_manifest()  # again, under the lock
    if resume:
        if old is None:
            raise SweepError(f"{words.resume}: {out} holds no sweep (no manifest.json); start it without "
                             f"{words.resume}")
        _check_resume(old, sweep, plan, arch, fp, limit, words)
    elif old is not None:
        raise SweepError(f"{words.out} {out} already holds sweep '{old.get('name')}'; add {words.resume} to finish "
                         "it, or choose another folder")
    columns = _columns(sweep, plan)
    if resume:
        manifest = old
        store.clean_temporaries()
        manifest.setdefault("notes", [])
        manifest.setdefault("timings", {"expand_s": 0.0, "validate_s": 0.0, "kernel_s": 0.0, "write_s": 0.0,
                                        "assemble_s": 0.0})
        manifest["chunk_sizes"] = sizes
        manifest["input_hashes"] = dict(sweep.input_hashes)  # checked equal; adds files found since
    else:
        manifest = _manifest(sweep, plan, arch, fp, limit, requested, sizes, scheduler)
    if words is CLI:
        def warn(note: str) -> None:
            print(f"warning: {note}", file=sys.stderr)
    else:
        def warn(note: str) -> None:
            warnings.warn(note, StoreWarning, stacklevel=4)
    if resume:  # the sweep file is the one the manifest was made from (checked): its notes again
        manifest["step_notes"] = sweep.step_notes()
    for note in manifest["step_notes"]:  # kept in the manifest for the report
        warn(note)
    checked = _take_stock(store, manifest, plan, sweep, columns, warn) if resume else None
    done = checked.done if checked is not None else np.zeros(plan.n_runs, dtype=bool)
    manifest["timings"]["expand_s"] += t_expand
    session = {"started": _now(), "resume": resume, "runs_before": int(done.sum()), "scheduler": scheduler,
               "pid": os.getpid()}
    manifest.setdefault("sessions", []).append(session)
    manifest["finished"] = None
    inputs = _Inputs(sweep, manifest.get("input_hashes") or sweep.input_hashes, manifest.get("sweep_hash", sweep.hash))
    store.write_manifest(manifest)

    n_left = int((~done).sum())
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=plan.n_runs, initial=int(done.sum()), unit="run", desc=spec.name, file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.05)
        if resume:
            log(f"resuming: {int(done.sum())} of {plan.n_runs} runs are done, {n_left} to go")
    runner = _Runner(sweep, plan, store, manifest, arch, fp, log, bar, on_chunk, inputs, budget, words)

    def close_session(interrupted: bool, error: str | None = None) -> None:
        wall = time.perf_counter() - t_session
        session.update(ended=_now(), wall_time_s=wall, runs_after=runner.done, interrupted=interrupted)
        if error:
            session["error"] = error
        manifest["wall_time_s"] = float(manifest.get("wall_time_s", 0.0)) + wall
        store.write_manifest(manifest)

    def execute(todo: np.ndarray, next_id: int) -> None:
        chunks = _chunks(sweep, plan, todo, sizes, next_id)
        if scheduler:
            runner.run_dask(scheduler, chunks)
        else:
            runner.run_local(chunks)

    try:
        try:
            if n_left:
                execute(done, checked.next_id if checked is not None else 0)
            # assembly: every chunk is checked again; what fails is set aside and run again
            for _ in range(MAX_REPAIRS):
                checked = _take_stock(store, manifest, plan, sweep, columns, warn)
                runner.done = checked.runs_done
                if checked.done.all():
                    break
                store.write_manifest(manifest)
                execute(checked.done, checked.next_id)
            else:
                raise SweepError(f"chunks of the sweep in {out} kept failing their checks after "
                                 f"{MAX_REPAIRS} repairs: is something else writing to the folder?")
            t = time.perf_counter()
            with _defer_sigint():
                manifest["results"] = store.assemble(checked.records, plan.n_runs, columns)
                if spec.scoring is not None:
                    manifest["points"] = _write_points(store.dir)
                manifest["timings"]["assemble_s"] += time.perf_counter() - t
                manifest["finished"] = _now()
                manifest["status_counts"] = dict(manifest["results"]["status_counts"])
                close_session(False)
        except StoreWriteError as exc:
            msg = (f"{words.out} {out}: {exc}; the {runner.done} of {plan.n_runs} runs stored before are kept: "
                   f"free some space, then {words.run_again}")
            with contextlib.suppress(StoreWriteError):
                close_session(True, msg)
            raise SweepError(msg) from None
        except ConfigError as exc:
            with contextlib.suppress(StoreWriteError):
                close_session(True, str(exc))
            raise
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        with _defer_sigint(), contextlib.suppress(StoreWriteError):
            close_session(True)
        if words is CLI:
            how = f"ti-vehsim sweep {sweep.file} --out {out} --resume"
        else:
            how = f"run_sweep({str(sweep.file)!r}, {str(out)!r}, resume=True)"
        print(f"\ninterrupted: {runner.done} of {plan.n_runs} runs are saved in {out} "
              f"({len(manifest['chunks_done'])} chunks); finish the sweep with:\n  {how}", file=sys.stderr)
        raise
    finally:
        if bar is not None:
            bar.close()
    return manifest


def _write_points(folder: Path) -> str:
    """``points.csv`` of a scored sweep (competition points per design point, as the report ranks
    them), written whole or not at all; a StoreWriteError when the disk refuses it."""
    from ..scoring import points_of

    atomic_write_bytes(folder / "points.csv", points_of(folder).to_csv(index=False).encode())
    return "points.csv"


def _take_stock(store: Store, manifest: dict, plan: Plan, sweep: Sweep, columns: list[str], warn) -> Any:
    """Check the stored chunks and make the manifest say what they hold (notes for what was set aside)."""
    checked = store.check_chunks(manifest, plan.n_runs, columns, sweep.scene_names)
    manifest["chunks_done"] = [checked.records[c] for c in sorted(checked.records)]
    manifest["chunk_checksums"] = CHECKSUM
    manifest["runs_done"] = checked.runs_done
    manifest["status_counts"] = dict(checked.status_counts)
    for note in checked.notes:
        warn(note)
        manifest.setdefault("notes", []).append(f"{_now()}: {note}")
    return checked


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------
def main(args) -> int:
    t = time.perf_counter()
    try:
        m = _run(args.sweep, args.out, resume=bool(args.resume), scheduler=args.scheduler, chunk=args.chunk,
                 limit=args.limit, arch=args.arch, fp=args.fp, quiet=bool(args.quiet), memory_limit=None,
                 on_chunk=None, log=lambda msg: print(msg, file=sys.stderr), words=CLI)
    except KeyboardInterrupt:
        return 130
    wall = time.perf_counter() - t
    n = int(m["n_runs"])
    parts = ", ".join(f"{k} {int(v)}" for k, v in sorted(m["status_counts"].items(), key=lambda kv: -kv[1]))
    rate = n / wall if wall > 0 else math.inf
    print(f"{n} runs ({parts}) in {wall:.1f} s ({rate:.0f} runs/s) -> {Path(args.out) / 'results.parquet'}")
    if not args.quiet and any(k != "ok" for k in m["status_counts"]):
        for k, status, msg in Store(args.out).problem_summary():
            print(f"  {k} x {status}: {msg}", file=sys.stderr)
    return 0
