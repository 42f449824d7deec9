"""The results store of a sweep: chunk files, the manifest and the assembled results table.

Layout of ``DIR``::

    manifest.json              the sweep as given, resolved inputs, design, progress (chunks_done), times
    chunks/chunk_000123.parquet  the rows of one kernel launch (one row per run)
    results.parquet            every run, sorted by run_id (assembled at the end and on resume)

Every file is written to a temporary name in the same folder, flushed and fsync'ed, then moved
into place with ``os.replace`` (atomic on POSIX), so a kill at any moment leaves either the old
file or the new one, never half a file. The chunk files are the record of what is done: on
resume every complete chunk file is read back and checked against the plan (its run_ids must be
runs of the design and appear in no other chunk), stray temporary files are removed, and only
the runs in no chunk are run again.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .spec import SweepError

CHUNK_RE = re.compile(r"^chunk_(\d{6,})\.parquet$")


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _atomic_write(path: Path, write) -> None:
    """Write through ``write(file)`` to a temp file, fsync, rename over ``path``, fsync the folder."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    _fsync_dir(path.parent)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    _atomic_write(path, lambda f: f.write(data))


def atomic_write_parquet(path: Path, df: pd.DataFrame) -> None:
    table = pa.Table.from_pandas(df, preserve_index=False)
    _atomic_write(path, lambda f: pq.write_table(table, f))


class Store:
    def __init__(self, out: str | Path) -> None:
        self.dir = Path(out)
        self.chunks = self.dir / "chunks"
        self.manifest_path = self.dir / "manifest.json"
        self.results_path = self.dir / "results.parquet"

    # --- checks before any work ----------------------------------------------------------------
    def prepare(self, need_bytes: int) -> None:
        """Create the folders and prove they can be written (probe file, free space): a clear
        :class:`SweepError` here, before any simulation, instead of a failure after hours."""
        d = self.dir
        if d.exists() and not d.is_dir():
            raise SweepError(f"--out {d}: exists and is not a folder")
        try:
            self.chunks.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepError(f"--out {d}: cannot create the results folder ({exc.strerror or exc})") from None
        probe = self.chunks / f".probe_{uuid.uuid4().hex[:8]}"
        try:
            with open(probe, "wb") as f:
                f.write(b"\0" * 65536)
                f.flush()
                os.fsync(f.fileno())
            os.replace(probe, probe.with_name(probe.name + "_"))
            probe.with_name(probe.name + "_").unlink()
        except OSError as exc:
            for p in (probe, probe.with_name(probe.name + "_")):
                try:
                    p.unlink()
                except OSError:
                    pass
            raise SweepError(f"--out {d}: cannot write there ({exc.strerror or exc}); "
                             "choose a writable folder with free space") from None
        free = shutil.disk_usage(d).free
        if free < need_bytes:
            raise SweepError(f"--out {d}: only {free / 2**20:.1f} MiB free, the sweep needs about "
                             f"{need_bytes / 2**20:.1f} MiB for its results")

    # --- one process at a time ---------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self):
        """Hold ``DIR/.lock`` (flock) for the session: a second process on the same folder is refused.
        The kernel drops the lock when the holder dies, even by SIGKILL."""
        import fcntl

        path = self.dir / ".lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise SweepError(f"--out {self.dir}: another ti-vehsim process (pid {other}) is running this "
                                 "sweep; wait for it or stop it first") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            os.close(fd)

    # --- manifest ------------------------------------------------------------------------------
    def read_manifest(self) -> dict | None:
        if not self.manifest_path.exists():
            return None
        try:
            return json.loads(self.manifest_path.read_text())
        except (OSError, ValueError) as exc:
            raise SweepError(f"{self.manifest_path}: cannot be read ({exc})") from None

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        data = json.dumps(manifest, indent=1, allow_nan=False, default=_json_default).encode()
        atomic_write_bytes(self.manifest_path, data)

    # --- chunks --------------------------------------------------------------------------------
    def chunk_path(self, chunk_id: int) -> Path:
        return self.chunks / f"chunk_{chunk_id:06d}.parquet"

    def write_chunk(self, chunk_id: int, df: pd.DataFrame) -> Path:
        path = self.chunk_path(chunk_id)
        atomic_write_parquet(path, df)
        return path

    def clean_temporaries(self) -> int:
        n = 0
        for d in (self.dir, self.chunks):
            if not d.is_dir():
                continue
            for p in d.iterdir():
                if p.name.startswith(".") and (p.name.endswith(".tmp") or p.name.startswith(".probe_")):
                    try:
                        p.unlink()
                        n += 1
                    except OSError:
                        pass
        return n

    def read_chunks(self, n_runs: int) -> tuple[dict[int, pd.DataFrame], list[str]]:
        """Complete chunk files -> {chunk_id: rows}; checks run_ids are in range and unique across
        chunks. A file that cannot be read is renamed ``*.bad`` (its runs are run again)."""
        out: dict[int, pd.DataFrame] = {}
        notes: list[str] = []
        if not self.chunks.is_dir():
            return out, notes
        owner: dict[int, int] = {}
        for p in sorted(self.chunks.iterdir()):
            m = CHUNK_RE.match(p.name)
            if not m:
                continue
            cid = int(m.group(1))
            try:
                df = pd.read_parquet(p)
                ids = df["run_id"].to_numpy()
            except Exception as exc:  # noqa: BLE001 - any unreadable file is set aside, never trusted
                bad = p.with_name(p.name + ".bad")
                os.replace(p, bad)
                notes.append(f"{p.name} could not be read ({exc.__class__.__name__}); set aside as {bad.name}, "
                             "its runs will be run again")
                continue
            if len(ids) == 0 or ids.min() < 0 or ids.max() >= n_runs:
                raise SweepError(f"{p}: holds run_ids outside this sweep (0..{n_runs - 1}); "
                                 "the folder belongs to another sweep")
            for rid in ids.tolist():
                if rid in owner:
                    raise SweepError(f"{p}: run {rid} is also in chunk {owner[rid]}; the store is inconsistent")
                owner[rid] = cid
            out[cid] = df
        return out, notes

    def write_results(self, df: pd.DataFrame) -> None:
        atomic_write_parquet(self.results_path, df)


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")
