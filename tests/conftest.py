"""Shared fixtures: the repository's folders and a writer for small scene files."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
VEHICLES = SCENES / "vehicles"


@pytest.fixture
def write_scene(tmp_path):
    """write_scene(name, vehicle="fs_car", **scene_keys) -> path of a scene YAML in tmp_path."""

    def _write(name: str, vehicle: str = "fs_car", **keys) -> Path:
        doc = {"name": name, "vehicle": str(VEHICLES / f"{vehicle}.yaml")}
        doc.update(keys)
        doc.setdefault("limits", {"max_time": 30.0})
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path

    return _write
