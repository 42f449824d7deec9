"""ti_vehsim.bench: the report's shape and sanity on a tiny run (f64, the precision the reference
tests compile anyway; no cold-compile or start-up subprocesses)."""

from __future__ import annotations

import json
from argparse import Namespace

from ti_vehsim import bench


def test_bench_json_small(capsys):
    args = Namespace(json=True, arch="cpu", n="1,64", fp="f64", steps=100, cold=False, startup=False)
    assert bench.main(args) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n"] == 64 and res["fp"] == "f64"
    for key in ("vehicle_steps_per_s", "speedup_vs_numpy", "sim_seconds_per_wall_s", "compile_s",
                "python_single_vehicle_steps_per_s"):
        assert res[key] > 0, key
    assert [r["n"] for r in res["per_n"]] == [1, 64]
    for r in res["per_n"]:
        assert r["still_running"] >= r["n"]  # every vehicle stepped the whole measurement
        assert r["vehicle_steps_per_s"] > 0 and r["numpy_vehicle_steps_per_s"] > 0
        assert 0 < r["lane_bytes_per_vehicle"] < r["bytes_per_vehicle"]
        assert r["sim_seconds_per_wall_s"] == r["vehicle_steps_per_s"] * res["dt"]


def test_bench_table_and_bad_n(capsys):
    res = {"scene": "s", "arch": "cpu", "fp": "f32", "steps": 10, "cpu_count": 2, "processor": "x",
           "per_n": [{"n": 4, "vehicle_steps_per_s": 2e6, "sim_seconds_per_wall_s": 2e3, "first_call_s": 0.5,
                      "bytes_per_vehicle": 900, "numpy_vehicle_steps_per_s": 1e5, "numpy_bytes_per_vehicle": 5e3,
                      "speedup_vs_numpy": 20.0}],
           "python_single_vehicle_steps_per_s": 500.0, "python_single_vehicle_note": "NumPy at N = 1",
           "cold_compile_s": 30.0, "startup_warm_s": 2.0,
           "startup_warm_parts": {"import_s": 0.2, "init_s": 0.1, "first_launch_s": 1.5}}
    text = bench.format_table(res)
    assert "2.000 M" in text and "20.0x" in text and "warm cache" in text
    assert bench.main(Namespace(json=False, arch="cpu", n="0", fp="f32", steps=10)) == 2
