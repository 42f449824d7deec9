"""Sweeps on a Dask cluster: a LocalCluster of 2 worker processes on loopback gives the same table as
this machine alone, run for run, metric for metric (bit-identical); each worker initialises
Taichi once and runs several chunks with it."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

import ti_vehsim

ROOT = Path(__file__).resolve().parents[1]
THESIS = str(ROOT / "scenes" / "thesis_accel_100m.yaml")


def test_dask_local_cluster_equals_single_machine(tmp_path):
    distributed = pytest.importorskip("distributed")
    f = tmp_path / "dask.yaml"
    f.write_text(yaml.safe_dump({
        "name": "dask_test",
        "scenes": [THESIS],
        "factors": [{"path": "vehicle.mass.driver", "range": [0.0, 120.0]},
                    {"path": "vehicle.powertrain.final_drive", "range": [2.6, 3.4]},
                    {"path": "vehicle.cg.z", "levels": [0.15, 0.2, -0.1]}],  # -0.1: invalid rows
        "design": {"method": "halton", "n": 320, "seed": 8},
        "metrics": ["event_time", "top_speed", "max_pitch", "min_wheel_load"],
    }, sort_keys=False))
    local = ti_vehsim.run_sweep(f, tmp_path / "local", chunk=64)

    from ti_vehsim.sweep.worker import worker_state

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = ti_vehsim.run_sweep(f, tmp_path / "dask", chunk=64, scheduler=cluster.scheduler_address)
        states = client.run(worker_state)
    pd.testing.assert_frame_equal(remote, local, check_exact=True)
    assert (local["status"] == "invalid").sum() > 0 and (local["status"] == "ok").sum() > 150

    # both workers took chunks; each initialised Taichi once and reused it for all its chunks
    assert len(states) == 2
    assert all(s["key"] == ("cpu", "f32") for s in states.values())
    assert sum(s["chunks"] for s in states.values()) == 5
    m = json.loads((tmp_path / "dask" / "manifest.json").read_text())
    pids = {c["pid"] for c in m["chunks_done"]}
    assert pids == {s["pid"] for s in states.values()}
    assert m["scheduler"] == cluster.scheduler_address


def test_dask_local_shorthand_and_yaml_section(tmp_path):
    """``dask: {scheduler: local:2}`` in the YAML starts (and stops) its own LocalCluster."""
    pytest.importorskip("distributed")
    f = tmp_path / "d2.yaml"
    f.write_text(yaml.safe_dump({
        "name": "dask_yaml",
        "scenes": [THESIS],
        "factors": [{"path": "vehicle.mass.driver", "levels": [50.0, 70.0, 90.0]}],
        "dask": {"scheduler": "local:2"},
    }, sort_keys=False))
    remote = ti_vehsim.run_sweep(f, tmp_path / "dask")
    assert list(remote["status"]) == ["ok"] * 3
    assert remote["event_time"].is_monotonic_increasing
