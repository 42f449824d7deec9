"""ti_vehsim: batch vehicle-dynamics simulation for motorsport design work, on Taichi."""

__version__ = "0.1.0"


def run_sweep(path, out, **kwargs):
    """Run the sweep YAML ``path`` into the folder ``out``; returns the results table (pandas).
    Keyword arguments as :func:`ti_vehsim.sweep.runner.run_sweep` (resume, scheduler, chunk, limit,
    arch, fp, quiet, memory_limit, on_chunk)."""
    from .sweep.runner import run_sweep as _run

    return _run(path, out, **kwargs)
