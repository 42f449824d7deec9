"""The vehicle model as Taichi functions. Importing it first makes Taichi's Python front end faster
to start (``ti_vehsim.taichi_frontend``: same IR, same cache keys, same messages)."""

from ..taichi_frontend import install as _install

_install()
