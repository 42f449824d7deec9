"""ti_vehsim: batch vehicle-dynamics simulation for motorsport design work, on Taichi."""

import os as _os

__version__ = "0.1.0"

# Taichi prints a banner on import and a line on init; keep stdout for what commands print on purpose
_os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

from .simulate import RunResult, run_loaded, simulate  # noqa: E402  (the package attribute is the function)


def run_sweep(path, out, **kwargs):
    """Run the sweep YAML ``path`` into the folder ``out``; returns the results table (pandas).
    Keyword arguments as :func:`ti_vehsim.sweep.runner.run_sweep` (resume, scheduler, chunk, limit,
    arch, fp, quiet, memory_limit, on_chunk)."""
    from .sweep.runner import run_sweep as _run

    return _run(path, out, **kwargs)


__all__ = ["__version__", "simulate", "run_loaded", "RunResult", "run_sweep"]
