"""3D replay viewer for ti_vehsim traces (viser + trimesh).

Reads data only (docs/CONTRACTS.md); never imports the simulator core.

    from viewer import ReplayRun
    from viewer.app import serve, ReplayApp        # live app on 127.0.0.1
    from viewer.export import export_html           # self-contained offline replay
"""

from .data import ReplayRun

__all__ = ["ReplayRun"]
