"""Offline replays: record the replay scene with viser's scene serializer.

* ``export_html(runs, "run.html")`` writes ONE self-contained page (viser's bundled client with
  the recording inlined as base64).  It plays without Python, from ``file://`` or any static
  server.
* ``export_viser(runs, "site/")`` writes ``replay.viser`` plus a copy of viser's client as
  ``index.html``; serve the folder over HTTP and open ``index.html?playbackPath=replay.viser``
  (browsers block that fetch from ``file://``).

GUI widgets are not recorded by viser, so the readouts (time, speed, gear, lateral g and the
ghost time delta) are drawn as a scene label above the car.  The first run is the primary car,
the second (if given) the translucent ghost.
"""

from __future__ import annotations

import base64
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import viser

from .data import ReplayRun
from .scene import ReplayScene, configure_light_rendering

VIEWER_CLIENT = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


def _as_runs(runs: ReplayRun | Sequence[ReplayRun]) -> list[ReplayRun]:
    runs = [runs] if isinstance(runs, ReplayRun) else list(runs)
    if not runs:
        raise ValueError("export needs at least one run")
    if len(runs) > 2:
        raise ValueError(f"export takes a primary run and at most one ghost, got {len(runs)} runs")
    return runs


def record(runs: ReplayRun | Sequence[ReplayRun], fps: float = 30.0, *, light: bool = True,
           readout_period: float = 0.1, max_seconds: float | None = None,
           camera: tuple | None = None) -> bytes:
    """Record the replay at ``fps`` frames per (simulated) second; return the ``.viser`` bytes.

    ``camera=(position, look_at)`` overrides the initial overview camera of the page.
    """
    runs = _as_runs(runs)
    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        if light:
            configure_light_rendering(server)
        sc = ReplayScene(server, runs[0], runs[1] if len(runs) > 1 else None,
                         readout_period=readout_period)
        cam_pos, cam_look = sc.overview_camera if camera is None else camera
        server.initial_camera.position = cam_pos
        server.initial_camera.look_at = cam_look
        t0, t1 = float(sc.t[0]), float(sc.t[-1])
        if max_seconds is not None:
            t1 = min(t1, t0 + float(max_seconds))
        times = np.arange(t0, t1 + 1e-9, 1.0 / fps)
        frames = np.clip(np.searchsorted(sc.t, times + 1e-9, side="right") - 1, 0, sc.n - 1)
        sc.apply(int(frames[0]))
        ser = server.get_scene_serializer()
        step = 1.0 / fps
        for k in frames:
            sc.apply(int(k))
            ser.insert_sleep(step)
        return ser.serialize()
    finally:
        server.stop()


def html_from_recording(data: bytes, dark_mode: bool = False) -> str:
    """A self-contained page: viser's client with the recording injected (as ``as_html()``)."""
    b64 = base64.b64encode(data).decode("ascii")
    client = VIEWER_CLIENT.read_text(encoding="utf-8")
    inject = (f'<script>window.__VISER_EMBED_DATA__="{b64}";'
              f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};"
              f"</script>")
    head_end = client.index("</head>")
    return client[:head_end] + inject + client[head_end:]


def export_html(runs: ReplayRun | Sequence[ReplayRun], path: str | Path, fps: float = 30.0,
                **kwargs) -> Path:
    """Write a self-contained replay page to ``path``; return the path."""
    path = Path(path)
    data = record(runs, fps, **kwargs)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html_from_recording(data), encoding="utf-8")
    tmp.replace(path)
    return path


def export_viser(runs: ReplayRun | Sequence[ReplayRun], directory: str | Path, fps: float = 30.0,
                 *, name: str = "replay.viser", index: bool = True, html: bool = False,
                 **kwargs) -> dict[str, Path]:
    """Write ``directory/replay.viser`` and (``index=True``) viser's client as ``index.html``;
    with ``html=True`` also a self-contained ``replay.html`` from the same recording.
    Returns the written paths by kind ("viser", "index", "html")."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = record(runs, fps, **kwargs)
    out = {"viser": directory / name}
    out["viser"].write_bytes(data)
    if index:
        out["index"] = directory / "index.html"
        shutil.copyfile(VIEWER_CLIENT, out["index"])
    if html:
        out["html"] = directory / (Path(name).stem + ".html")
        out["html"].write_text(html_from_recording(data), encoding="utf-8")
    return out
