"""Property-based hardening (issue 7): mutated and random documents thrown at every loader end in a
clean ConfigError or a valid model, never any other exception."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ti_vehsim.config.load import ConfigError, load_scene, load_vehicle, read_yaml
from conftest import ROOT, SCENES, VEHICLES

SWEEPS = ROOT / "sweeps"
SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**9, 10**9),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                    st.sampled_from([-1.0, 0.0, 1e300, -1e-300, math.inf, "1e3", "nan"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=8)


def _paths(doc, prefix=()):
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, prefix + (i,))
    return out


@st.composite
def mutated(draw, base: dict):
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for part in path[:-1]:
            parent = parent[part]
        action = draw(st.sampled_from(["replace", "delete", "add", "duplicate_type"]))
        key = path[-1]
        if action == "replace":
            parent[key] = draw(values)
        elif action == "delete":
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=10))] = draw(values)
        else:
            parent[key] = [parent[key]] if not isinstance(parent[key], list) else {"x": parent[key]}
    return doc


def _check(loader, path: Path):
    try:
        loader(path)
    except ConfigError as exc:
        assert str(exc).strip() and "Traceback" not in str(exc)


def _dump(tmp_path: Path, name: str, doc) -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, allow_unicode=True))
    return p


FS = yaml.safe_load((VEHICLES / "fs_car.yaml").read_text())
THESIS = yaml.safe_load((VEHICLES / "thesis_car.yaml").read_text())


@SETTINGS
@given(doc=st.one_of(mutated(FS), mutated(THESIS)))
def test_vehicle_loader(tmp_path, doc):
    _check(load_vehicle, _dump(tmp_path, "v.yaml", doc))


SCENE_DOCS = []
for name in ("fs_autocross.yaml", "thesis_slalom.yaml", "fs_steady_circle.yaml", "thesis_rig_sine.yaml"):
    d = yaml.safe_load((SCENES / name).read_text())
    d["vehicle"] = str(VEHICLES / Path(d["vehicle"]).name)
    if isinstance(d.get("track"), str):
        d["track"] = yaml.safe_load((SCENES / d["track"]).read_text())
    SCENE_DOCS.append(d)


@SETTINGS
@given(doc=st.one_of(*[mutated(d) for d in SCENE_DOCS]))
def test_scene_loader_with_inline_tracks(tmp_path, doc):
    _check(load_scene, _dump(tmp_path, "s.yaml", doc))


SWEEP_FILES = sorted(SWEEPS.glob("*.yaml"))


@pytest.mark.skipif(not SWEEP_FILES, reason="no shipped sweeps")
@SETTINGS
@given(data=st.data())
def test_sweep_loader(tmp_path, data):
    from ti_vehsim.sweep import load_sweep_file

    src = data.draw(st.sampled_from(SWEEP_FILES))
    base = yaml.safe_load(src.read_text())
    base["scenes"] = [str((src.parent / s).resolve()) for s in base.get("scenes", [])]
    doc = data.draw(mutated(base))
    _check(load_sweep_file, _dump(tmp_path, "w.yaml", doc))


@SETTINGS
@given(text=st.text(max_size=200))
def test_random_text_is_never_a_crash(tmp_path, text):
    p = tmp_path / "r.yaml"
    p.write_text(text)
    for loader in (read_yaml, load_vehicle, load_scene):
        _check(loader, p)
