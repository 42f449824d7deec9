"""Running one chunk: the same function serves this process and Dask workers.

A chunk arrives prepared (:class:`~ti_vehsim.sweep.launch.Prepared`: the client validates every run
and builds the packed parameter arrays, so invalid runs never travel and workers need no access to
the YAML files). Taichi is initialised once per worker process: the (arch, fp) it was started with
is kept in ``_WORKER`` and ``ensure_init`` caches the runtime and the compiled batches, so every
later chunk on that worker reuses them.
"""

from __future__ import annotations

import os
import time
from typing import Callable, Sequence

import numpy as np

_WORKER: dict = {}


def worker_state() -> dict:
    return dict(_WORKER, pid=os.getpid())


def _init(arch: str, fp: str) -> None:
    key = (arch, fp)
    if _WORKER.get("key") == key:
        return
    from .. import speed_up_taichi_start

    speed_up_taichi_start()  # before the model's modules are imported (it also speeds up their decoration)
    from ..engine.batch import ensure_init

    t = time.perf_counter()
    ensure_init(arch, fp)
    _WORKER.update(key=key, init_s=time.perf_counter() - t, chunks=0)


def run_chunk(chunk_id: int, prepared, metrics: Sequence[str], arch: str = "cpu", fp: str = "f32",
              on_progress: Callable[[int, int], None] | None = None) -> dict:
    """Simulate the valid runs of one prepared chunk, in ``prepared.order``; returns statuses,
    messages and a (n, len(metrics)) float64 matrix, plus timings and which process ran it."""
    _init(arch, fp)
    from ..engine.layout import PARAM_LAYOUT, column
    from ..simulation import run_loaded, run_packed

    t = time.perf_counter()
    n = prepared.n
    status, message = [], []
    M = np.full((n, len(metrics)), np.nan)
    row = 0

    def progress(before: int):
        if on_progress is None:
            return None
        return lambda done, total: on_progress(before + done, n)

    full_grip = column(PARAM_LAYOUT, "plan", "full_grip")
    for la in prepared.launches:
        params = la.params
        if "plan_lap_time" not in metrics:  # the full-grip plan only gives that metric: the driver's plan only
            params = params.copy()
            params[:, full_grip] = 0.0
        st, msg, values = run_packed(la.scene, params, la.state, la.max_steps, arch=arch, fp=fp,
                                     on_progress=progress(row))
        k = len(st)
        status += st
        message += msg
        for j, m in enumerate(metrics):
            M[row:row + k, j] = values.get(m, np.nan)
        row += k
    if prepared.loaded:
        res = run_loaded(list(prepared.loaded), None, arch=arch, fp=fp, on_progress=progress(row))
        for r in res:
            status.append(r.status)
            message.append(r.message)
            M[row] = [r.metrics.get(m, np.nan) for m in metrics]
            row += 1
    _WORKER["chunks"] = _WORKER.get("chunks", 0) + 1
    return {"chunk_id": chunk_id, "status": status, "message": message, "metrics": M,
            "kernel_s": time.perf_counter() - t, "pid": os.getpid(), "init_s": _WORKER.get("init_s", 0.0)}
