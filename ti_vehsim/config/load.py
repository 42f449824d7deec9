"""YAML -> validated specs, with errors that name the file, the line, the key and what was expected.

Every user file goes through :func:`read_yaml` (a safe loader that also rejects duplicate keys and
remembers the line of every key) and :func:`validate` (pydantic, with the error turned into one
clear sentence per problem). Dotted override paths (``vehicle.powertrain.gear_ratios[2]``) are
checked against the schema before they are applied, so a misspelt factor is an error, not a
silently ignored setting.
"""

from __future__ import annotations

import difflib
import functools
import os
import re
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml
from pydantic import BaseModel, ValidationError

from .schema import SceneSpec, VehicleSpec


class ConfigError(ValueError):
    """A user-facing configuration problem. ``str(err)`` is the whole message."""


# --------------------------------------------------------------------------------------------
# YAML with line numbers
# --------------------------------------------------------------------------------------------
class _Loader(yaml.SafeLoader):
    pass


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise ConfigError(
                f"line {key_node.start_mark.line + 1}: key '{key}' appears twice "
                f"(first on line {seen[key]})"
            )
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _line_map(node: yaml.Node, path: tuple = (), out: dict | None = None) -> dict[tuple, int]:
    out = {} if out is None else out
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value
            out[path + (key,)] = k.start_mark.line + 1
            _line_map(v, path + (key,), out)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _line_map(v, path + (i,), out)
    return out


_YAML_CACHE: dict[tuple, tuple[dict, dict[tuple, int]]] = {}


def read_yaml(path: str | Path) -> tuple[dict, dict[tuple, int]]:
    """Read a YAML mapping safely. Returns the data and a map key-path -> line number. Parsed files are
    cached by (path, mtime, size), so a sweep of thousands of runs parses each file once: treat the
    data as read-only (``set_path`` copies what it changes)."""
    path = Path(path)
    try:
        st = path.stat()
        key = (_resolved(str(path)), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None
    if key is not None and key in _YAML_CACHE:
        return _YAML_CACHE[key]
    data, lines = _read_yaml_uncached(path)
    if key is not None:
        if len(_YAML_CACHE) > 256:
            _YAML_CACHE.clear()
        _YAML_CACHE[key] = (data, lines)
    return data, lines


def _read_yaml_uncached(path: Path) -> tuple[dict, dict[tuple, int]]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.__class__.__name__}: {exc})") from None
    try:
        node = yaml.compose(text, Loader=_Loader)
        data = yaml.load(text, Loader=_Loader)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}{where}: not valid YAML ({problem})") from None
    except RecursionError:
        raise ConfigError(f"{path}: YAML nested too deeply") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level, got {type(data).__name__}")
    return data, (_line_map(node) if node is not None else {})


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------
def _fmt_path(loc: Iterable) -> str:
    s = ""
    for part in loc:
        if isinstance(part, int):
            s += f"[{part}]"
        else:
            s += ("." if s else "") + str(part)
    return s or "(top level)"


def _unwrap(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic model classes an annotation can hold (through Optional/Union/Annotated/list)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(annotation)[0])
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", ())):
        out = []
        for a in typing.get_args(annotation):
            out += _unwrap(a)
        return out
    if origin in (list, tuple):
        args = typing.get_args(annotation)
        return _unwrap(args[0]) if args else []
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return []


@functools.lru_cache(maxsize=1024)  # the schema is fixed: a sweep takes the same steps for every run
def _schema_step(models: tuple, part: str) -> tuple[tuple[str, ...], tuple]:
    """The key names the candidate ``models`` allow (sorted), and the models that key ``part`` can hold.
    Shared by the override walk and the error messages; cached, so callers get tuples."""
    names = tuple(sorted({n for m in models for n in m.model_fields}))
    nxt: list[type[BaseModel]] = []
    for m in models:
        f = m.model_fields.get(part)
        if f is not None:
            nxt += _unwrap(f.annotation)
    return names, tuple(nxt)


def _model_at(model: type[BaseModel], loc: tuple, data: Any) -> tuple[list[type[BaseModel]], tuple]:
    """Walk ``loc`` (data keys, no union tags) through the schema; returns the candidate models."""
    models = [model]
    for part in loc:
        if isinstance(part, int):
            data = data[part] if isinstance(data, list) and part < len(data) else None
            continue
        nxt = list(_schema_step(tuple(models), part)[1])
        data = data.get(part) if isinstance(data, dict) else None
        models = _pick_union(nxt, data)
    return models, loc


def _pick_union(models: list[type[BaseModel]], data: Any) -> list[type[BaseModel]]:
    if len(models) > 1 and isinstance(data, dict) and "model" in data:
        chosen = [m for m in models if _literal_of(m, "model") == data["model"]]
        if chosen:
            return chosen
    return models


def _literal_of(model: type[BaseModel], field: str) -> Any:
    f = model.model_fields.get(field)
    if f is None:
        return None
    args = typing.get_args(f.annotation)
    return args[0] if args else None


def _strip_tags(model: type[BaseModel], loc: tuple) -> tuple:
    """Remove pydantic's union-tag entries (e.g. 'thesis_hoosier') from an error location."""
    out: list = []
    models = [model]
    for part in loc:
        if isinstance(part, int):
            out.append(part)
            continue
        names, nxt = _schema_step(tuple(models), part)
        if part not in names and models:
            tags = {_literal_of(m, "model") for m in models}
            if part in tags:
                models = [m for m in models if _literal_of(m, "model") == part]
                continue
        out.append(part)
        models = list(nxt) or models
    return tuple(out)


def _describe_input(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def _message(err: dict, model: type[BaseModel], data: Any) -> tuple[tuple, str]:
    loc = _strip_tags(model, tuple(err["loc"]))
    kind = err["type"]
    if kind == "extra_forbidden":
        parent, key = loc[:-1], loc[-1]
        models, _ = _model_at(model, parent, data)
        names = _schema_step(tuple(models), str(key))[0]
        close = difflib.get_close_matches(str(key), names, n=1, cutoff=0.6)
        hint = f" (did you mean '{close[0]}'?)" if close else f" (expected one of: {', '.join(names)})"
        return loc, f"unknown key '{key}'{hint}"
    if kind == "missing":
        parent, key = loc[:-1], loc[-1]
        models, _ = _model_at(model, parent, data)
        desc = ""
        for m in models:
            f = m.model_fields.get(key)
            if f is not None and f.description:
                desc = f": {f.description}"
        return loc, f"missing key '{key}'{desc}"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        return loc, err["msg"].replace("Input tag", "'model'")
    if kind in ("float_type", "int_type", "bool_type", "string_type", "float_parsing", "int_parsing"):
        expected = {"float_type": "a number", "float_parsing": "a number", "int_type": "an integer",
                    "int_parsing": "an integer", "bool_type": "true or false", "string_type": "a string"}[kind]
        return loc, f"expected {expected}, got {_describe_input(err.get('input'))}"
    if kind == "finite_number":
        return loc, f"expected a finite number, got {err.get('input')!r}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        return loc, f"{err['msg'].replace('Input should be', 'must be')}, got {err.get('input')!r}"
    if kind == "value_error":
        return loc, str(err.get("ctx", {}).get("error", err["msg"])).removeprefix("Value error, ")
    if kind in ("model_type", "dict_type"):
        return loc, f"expected a mapping of keys, got {_describe_input(err.get('input'))}"
    if kind == "list_type":
        return loc, f"expected a list, got {_describe_input(err.get('input'))}"
    return loc, err["msg"]


def validate(model: type[BaseModel], data: Mapping, file: str | Path, lines: Mapping[tuple, int] | None = None,
             prefix: tuple = (), context: dict | None = None) -> BaseModel:
    """Validate ``data`` against ``model``; raise :class:`ConfigError` naming file, line and key."""
    lines = lines or {}
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        msgs = []
        for err in exc.errors(include_url=False):
            loc, text = _message(err, model, data)
            line = None
            for n in range(len(loc), -1, -1):
                if tuple(loc[:n]) in lines:
                    line = lines[tuple(loc[:n])]
                    break
            where = f"{file}:{line}" if line else f"{file}"
            key = _fmt_path(prefix + tuple(loc))
            msgs.append(f"{where}: {text}" if not loc else f"{where}: {key}: {text}")
        raise ConfigError("\n".join(dict.fromkeys(msgs))) from None


# --------------------------------------------------------------------------------------------
# Dotted override paths
# --------------------------------------------------------------------------------------------
_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def parse_path(path: str) -> tuple:
    """'vehicle.powertrain.gear_ratios[2]' -> ('vehicle', 'powertrain', 'gear_ratios', 2)."""
    if not isinstance(path, str) or not path:
        raise ConfigError(f"override path {path!r}: expected a dotted key path such as vehicle.mass.driver")
    return _parse_path(path)


@functools.lru_cache(maxsize=4096)  # a sweep parses the same few keys for every run
def _parse_path(path: str) -> tuple:
    out: list = []
    for piece in path.split("."):
        m = _PART.match(piece)
        if not m:
            raise ConfigError(f"override path '{path}': '{piece}' is not a key (letters, digits, _, optional [index])")
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return tuple(out)


def set_path(data: dict, model: type[BaseModel], path: tuple, value: Any, shown: str) -> dict:
    """A copy of raw ``data`` with ``value`` at ``path``, each key checked against ``model``. Only the
    containers along the path are copied; ``data`` itself is left untouched."""
    root = dict(data)
    node: Any = root
    models = [model]
    for i, part in enumerate(path):
        last = i == len(path) - 1
        if isinstance(part, int):
            if not isinstance(node, list):
                raise ConfigError(f"override '{shown}': {_fmt_path(path[:i])} is not a list")
            if part >= len(node):
                raise ConfigError(f"override '{shown}': index {part} is past the end of "
                                  f"{_fmt_path(path[:i])} ({len(node)} entries)")
        else:
            if not isinstance(node, dict):
                raise ConfigError(f"override '{shown}': {_fmt_path(path[:i])} is not a mapping")
            models = _pick_union(models, node)
            names, nxt = _schema_step(tuple(models), part)
            if part not in names:
                close = difflib.get_close_matches(part, names, n=1, cutoff=0.6)
                hint = f"; did you mean '{_fmt_path(path[:i] + (close[0],))}'?" if close else ""
                raise ConfigError(f"override '{shown}': no key '{part}' at "
                                  f"{_fmt_path(path[:i]) if i else 'the top level'}{hint}")
            models = list(nxt)
        if last:
            node[part] = value
            break
        child = node[part] if (isinstance(part, int) or part in node) else None
        if child is None:
            child = {}
        child = list(child) if isinstance(child, list) else (dict(child) if isinstance(child, dict) else child)
        node[part] = child
        node = child
    return root


def parse_value(text: str) -> Any:
    """A command-line value: YAML scalar syntax (50, 1.5e3, true, [1, 2])."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f"value {text!r} is not a YAML scalar or list") from None


# --------------------------------------------------------------------------------------------
# Vehicles and scenes
# --------------------------------------------------------------------------------------------
def display_path(p: Path) -> Path:
    """A path as short as it can be shown: relative to the working directory when inside it."""
    return _display_path(str(p), os.getcwd())


@functools.lru_cache(maxsize=4096)
def _display_path(p: str, cwd: str) -> Path:
    # memoised: a sweep asks for the same few files thousands of times, and resolve() walks the
    # file system each time (it was half of a run's validation time)
    path = Path(os.path.normpath(p))
    try:
        return Path(_resolved(str(path))).relative_to(cwd)
    except ValueError:
        return path


@functools.lru_cache(maxsize=4096)
def _resolved(p: str) -> str:
    return str(Path(p).resolve())


class LoadedScene(typing.NamedTuple):
    scene: SceneSpec
    vehicle: VehicleSpec
    scene_file: Path
    vehicle_file: Path


def _resolve_track(data: dict, path: Path, lines: Mapping[tuple, int]) -> dict:
    """``track: tracks/x.yaml`` (a file) or an inline section -> a validated TrackSpec in the data."""
    from ..track.spec import TrackSpec

    raw = data.get("track")
    if raw is None or isinstance(raw, TrackSpec):
        return data
    if isinstance(raw, str):
        tfile = display_path(path.parent / raw)
        if not tfile.is_file():
            raise ConfigError(f"{path}:{lines.get(('track',))}: track: file '{raw}' not found (looked for {tfile})")
        tdata, tlines = read_yaml(tfile)
        spec = validate(TrackSpec, tdata, tfile, tlines, context={"base_dir": tfile.parent})
    elif isinstance(raw, dict):
        sub = {k[1:]: v for k, v in lines.items() if k[:1] == ("track",)}
        spec = validate(TrackSpec, raw, path, sub, prefix=("track",), context={"base_dir": path.parent})
    else:
        raise ConfigError(f"{path}:{lines.get(('track',))}: track: expected a track file name or a mapping")
    return {**data, "track": spec}


def load_vehicle(path: str | Path, overrides: Mapping[str, Any] | None = None) -> VehicleSpec:
    path = Path(path)
    data, lines = read_yaml(path)
    for key, value in (overrides or {}).items():
        data = set_path(data, VehicleSpec, parse_path(key), value, key)
    return validate(VehicleSpec, data, path, lines)  # type: ignore[return-value]


def load_scene(path: str | Path, overrides: Mapping[str, Any] | None = None) -> LoadedScene:
    """Load a scene and its vehicle. Override keys start with ``vehicle.`` or name scene keys."""
    path = Path(path)
    data, lines = read_yaml(path)
    veh_over: dict[str, Any] = {}
    for key, value in (overrides or {}).items():
        parts = parse_path(key)
        if parts[0] == "vehicle" and len(parts) > 1:
            veh_over[key[len("vehicle."):]] = value
        else:
            data = set_path(data, SceneSpec, parts, value, key)
    data = _resolve_track(data, path, lines)
    scene: SceneSpec = validate(SceneSpec, data, path, lines)  # type: ignore[assignment]
    vfile = display_path(path.parent / scene.vehicle)
    if not vfile.is_file():
        line = lines.get(("vehicle",))
        raise ConfigError(f"{path}:{line}: vehicle: file '{scene.vehicle}' not found (looked for {vfile})")
    try:
        vehicle = load_vehicle(vfile, veh_over)
    except ConfigError as exc:
        text = str(exc)
        if veh_over:
            text = re.sub(r"override '", "override 'vehicle.", text)
            text = re.sub(r"did you mean '", "did you mean 'vehicle.", text)
        raise ConfigError(text) from None
    return LoadedScene(scene, vehicle, path, vfile)
