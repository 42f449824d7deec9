"""Sweep throughput: ``python -m ti_vehsim.sweep.bench [--sizes 1,100,1000,10000] [--json]``.

Runs the first N runs of ``sweeps/bench_accel.yaml`` (a Monte-Carlo of the FS acceleration event)
through the whole sweep machinery (expand, validate, kernel, chunk writes, assembly) in one warm
process: each batch size bucket is run once first so that kernel loading (offline cache) is not
counted. Prints runs/s, simulated seconds per second and the wall-time breakdown from the
manifest.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

SWEEP = Path(__file__).resolve().parents[2] / "sweeps" / "bench_accel.yaml"


def measure(n: int, out: Path, chunk: int | None = None) -> dict:
    from .runner import run_sweep

    if out.exists():
        shutil.rmtree(out)
    t = time.perf_counter()
    df = run_sweep(SWEEP, out, limit=n, chunk=chunk)
    wall = time.perf_counter() - t
    m = json.loads((out / "manifest.json").read_text())
    tm = m["timings"]
    sim = float(df["sim_time"].sum())
    return {"runs": n, "wall_s": wall, "runs_per_s": n / wall, "sim_s_per_s": sim / wall,
            "sim_s_per_run": sim / n, "ok": int((df["status"] == "ok").sum()),
            "expand_s": tm["expand_s"], "validate_s": tm["validate_s"], "kernel_s": tm["kernel_s"],
            "write_s": tm["write_s"] + tm["assemble_s"],
            "other_s": wall - sum(tm[k] for k in ("expand_s", "validate_s", "kernel_s", "write_s", "assemble_s")),
            "chunks": len(m["chunks_done"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ti_vehsim.sweep.bench")
    ap.add_argument("--sizes", default="1,100,1000,10000")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="ti_vehsim_bench_"))
    try:
        t = time.perf_counter()
        from ..engine.batch import capacity_for

        for cap in sorted({capacity_for(min(n, 4096)) for n in sizes}):  # warm every bucket
            measure(min(cap, max(sizes)), tmp / "warm")
        warm = time.perf_counter() - t
        rows = [measure(n, tmp / f"n{n}") for n in sizes]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    if args.json:
        print(json.dumps({"rows": rows, "warmup_s": warm, "cpus": os.cpu_count(), "loadavg": load}))
        return 0
    print(f"sweep throughput, fs_accel_75m (about {rows[-1]['sim_s_per_run']:.2f} s simulated per run), "
          f"{os.cpu_count()} CPUs, load average {load}")
    print(f"{'runs':>6} {'wall s':>8} {'runs/s':>8} {'sim-s/s':>9} {'expand':>7} {'validate':>9} {'kernel':>7} "
          f"{'write':>6} {'other':>6} {'chunks':>6}")
    for r in rows:
        print(f"{r['runs']:>6} {r['wall_s']:>8.2f} {r['runs_per_s']:>8.1f} {r['sim_s_per_s']:>9.0f} "
              f"{r['expand_s']:>7.2f} {r['validate_s']:>9.2f} {r['kernel_s']:>7.2f} {r['write_s']:>6.2f} "
              f"{r['other_s']:>6.2f} {r['chunks']:>6}")
    print(f"(warm-up of the batch buckets: {warm:.1f} s, not counted)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
