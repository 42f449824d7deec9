"""Declarations every subsystem makes of its parameters, state and trace channels (no Taichi here).

A subsystem module (``model/tyre.py``, ``model/aero.py``, ...) declares

* ``PARAMS``: a :class:`Group` of the per-vehicle parameters its ``ti.func``s read, each with its
  unit and meaning, and ``params(vehicle, scene) -> dict`` that converts the validated specs into
  them (SI; the only place where that subsystem's YAML keys are read);
* ``STATE``: a :class:`Group` of its state members and, where they do not start at zero,
  ``initial_state(vehicle, scene) -> dict``;
* ``TRACE``: its trace channels (:class:`Channel`), read from the state (and, for a derived channel,
  the parameters) only when a trace sample is recorded.

``ti_vehsim.engine.layout`` builds the device structs, the packed host layout of the upload and
download, and the trace-channel list from these declarations, so a new parameter is declared once,
next to the physics that uses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

REAL = "real"
I32 = "i32"
VEC4 = "vec4"


def vec(n: int) -> tuple[str, int]:
    """A fixed-length vector member (tables, gear ratios)."""
    return ("vec", int(n))


_NUMBERS = frozenset((float, int, np.float64))


def plain_numbers(values) -> bool:
    """Whether every value is a Python or numpy float or an int (one car's numbers, not arrays over
    lanes): told by type, as np.ndim costs ~2 us a value, about 140 times a car."""
    return all(type(v) in _NUMBERS for v in values)


def host_vector(*values) -> np.ndarray:
    """A vector parameter's host value from its entries: shape (k,) from numbers, (n, k) where some
    entries are arrays over n lanes (a sweep converts a chunk of vehicles at once)."""
    if plain_numbers(values) or all(np.ndim(v) == 0 for v in values):
        return np.array(values)
    return np.stack(np.broadcast_arrays(*values), axis=-1)


def width(kind: object) -> int:
    """Packed width of a member: 0 for a scalar, else its number of components."""
    if kind == VEC4:
        return 4
    if isinstance(kind, tuple) and kind[0] == "vec":
        return int(kind[1])
    return 0


@dataclass(frozen=True)
class Member:
    name: str
    unit: str
    meaning: str
    kind: object = REAL

    @property
    def is_int(self) -> bool:
        return self.kind == I32


def real(name: str, unit: str, meaning: str) -> Member:
    return Member(name, unit, meaning, REAL)


def integer(name: str, unit: str, meaning: str) -> Member:
    return Member(name, unit, meaning, I32)


def wheels(name: str, unit: str, meaning: str) -> Member:
    """One value per wheel, FL, FR, RL, RR."""
    return Member(name, unit, meaning, VEC4)


def vector(name: str, n: int, unit: str, meaning: str) -> Member:
    return Member(name, unit, meaning, vec(n))


@dataclass(frozen=True)
class Group:
    """The parameters (or the state) of one subsystem: a nested struct ``p.<name>`` on the device."""

    name: str
    members: tuple[Member, ...]

    def __init__(self, name: str, members) -> None:
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "members", tuple(members))
        names = tuple(m.name for m in self.members)
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"group {name}: members declared twice: {sorted(dup)}")
        object.__setattr__(self, "_names", names)
        object.__setattr__(self, "_zeros", {m.name: (0.0,) * width(m.kind) if width(m.kind) else
                                            (0 if m.is_int else 0.0) for m in self.members})

    def names(self) -> tuple[str, ...]:
        return self._names

    def zeros(self) -> dict[str, object]:
        """Every member at zero (a per-wheel member as four zeros)."""
        return dict(self._zeros)


WHEEL_SUFFIXES = ("fl", "fr", "rl", "rr")


@dataclass(frozen=True)
class Channel:
    """A trace channel: ``get(s)`` reads it from the device state inside the recording ``ti.func``
    (a per-wheel channel returns the wheels' vector and becomes ``name_fl`` ... ``name_rr``).

    A channel that is not a state member but a function of the state and the vehicle's parameters
    (``needs_params``) has ``get(p, s)``: it is computed only when a trace sample is recorded, so it
    costs the step nothing and needs no state member."""

    name: str
    unit: str
    meaning: str
    get: Callable = field(compare=False)
    per_wheel: bool = False
    needs_params: bool = False

    def read(self, p, s):
        """The channel's value from the lane's parameters p and state s."""
        return self.get(p, s) if self.needs_params else self.get(s)

    def columns(self) -> tuple[str, ...]:
        if self.per_wheel:
            return tuple(f"{self.name}_{w}" for w in WHEEL_SUFFIXES)
        return (self.name,)


def channel(name: str, unit: str, meaning: str, get: Callable, *, needs_params: bool = False) -> Channel:
    return Channel(name, unit, meaning, get, needs_params=needs_params)


def wheel_channel(name: str, unit: str, meaning: str, get: Callable, *, needs_params: bool = False) -> Channel:
    return Channel(name, unit, meaning, get, per_wheel=True, needs_params=needs_params)
