"""The `musclegait serve` page: a trame (Vue 3 + Vuetify) application over named run files.

Server side: trame's shared state holds what every tab shows alike (the run cards, every
rollout row, the convergence plot, the default rollout), computed from `storage.web.views`; a
poll task re-reads each file's committed-generation counter and writer flag and refreshes it
when they move, so a run being written (SWMR) gains generations without a reload.

What one tab shows for its chosen rollout (details, plot, 3D frame) it asks for through
triggers that answer only that tab (`storage.web.page`): each tab has its own selection,
filters, sort, plot tab, frame, camera and play state. The 3D replay is `storage.replay.Scene`
in an offscreen PyVista plotter (EGL on a headless node) rendered to a JPEG for the frame and
camera asked; the browser needs no WebGL. A few plotters are kept, one per recently shown
rollout, so tabs replaying different rollouts do not rebuild scenes per frame.

Only the trame client's and its widget modules' own asset folders are served over HTTP; run
files are read here, named in the page by their position in the served list. Who may connect
and what a client may do: `storage.web.guard`.
"""
from __future__ import annotations

import asyncio
import base64
import io
import math
import os
import time
from collections import OrderedDict
from pathlib import Path

from gaits.errors import MusclegaitError
from storage import replay
from storage.web import guard, page
from storage.reader import Run
from storage.web import views
from storage.web.views import READ_ERRORS

PLAY_FPS = 20.0                 # replay frames per simulated second (real time)
VIEW_SIZE = (800, 608)
SCENES = 3                      # offscreen plotters kept (recently shown rollouts)
JPEG_QUALITY = 85


class Browser:
    """The served runs, the shared page state that depends on them, and the per-tab answers."""

    def __init__(self, server, paths, poll_s: float = 1.0):
        self.server, self.state = server, server.state
        self.runs = [Run(p, locking=False) for p in paths]
        self.poll_s = poll_s
        self.committed: list = [None] * len(self.runs)
        self.live: list = [False] * len(self.runs)
        self.ok: list[int] = []
        self.cards: list[dict] = []
        self.scenes = Scenes(VIEW_SIZE, SCENES)

    # ---- shared: runs, table, convergence ------------------------------------------------
    def refresh(self) -> None:
        """Re-read every run: cards, filters, rows and convergence, the default rollout."""
        cards, ok = [], []
        for n, run in enumerate(self.runs):
            try:
                self.committed[n] = run.meta["committed_generations"]
                c = views.card(run)
                ok.append(n)
            except READ_ERRORS as exc:
                self.committed[n] = None
                c = _error_card(run, exc)
                self.scenes.forget(n)
            self.live[n] = views.being_written(run)        # what poll compares, bad or not
            cards.append(c)
        rows = []
        for n in list(ok):
            try:
                rows += [{**r, "key": f"{n}:{r['id']}", "n": n}
                         for r in views.rows([self.runs[n]])]
            except READ_ERRORS as exc:
                cards[n] = _error_card(self.runs[n], exc)
                ok.remove(n)
        self.ok, self.cards = ok, cards
        healthy = [self.runs[n] for n in ok]
        s = self.state
        s.cards, s.rows = cards, rows
        s.headers = views.headers(cards)
        s.run_options = [{"title": cards[n]["name"], "value": n} for n in ok]
        s.live_count = sum(bool(c["live"]) for c in cards)
        try:
            opts = views.filter_options(healthy)
            s.gen_options, s.fail_options = opts["generations"], opts["failures"]
            s.convergence_fig = views.convergence(healthy)
        except READ_ERRORS as exc:
            s.convergence_fig = views.message_figure("convergence", " ".join(str(exc).split()))
        s.default_key = views.default_key(self.runs, ok)
        s.updated = time.strftime("%H:%M:%S")

    def _looks(self) -> tuple[list, list]:
        now, live = [], []
        for run in self.runs:
            try:
                now.append(run.meta["committed_generations"])
            except READ_ERRORS:
                now.append(None)
            live.append(views.being_written(run))
        return now, live

    async def poll(self) -> None:
        """Refresh when a file's committed-generation counter or writer flag moves or its
        readability changes; reading never locks the writer out (storage.reader opens per
        call)."""
        while True:
            await asyncio.sleep(self.poll_s)
            if self._looks() != (self.committed, self.live):
                with self.state:
                    self.refresh()

    # ---- one tab: its chosen rollout, its plot, its 3D frame -----------------------------
    def rollout(self, key=None, kind=None) -> dict:
        """Details and plot tabs of rollout `key` for the tab that asks (`views.rollout_view`;
        the tab then asks for the plot and the frame)."""
        return views.rollout_view(self.runs, self.cards, key, kind)

    def figure(self, key=None, kind=None) -> dict:
        return views.figure_view(self.runs, key, kind)

    def frame(self, key=None, frame=0, camera=None) -> dict:
        """The 3D view of rollout `key` at `frame` (of its real-time frames) seen by `camera`
        ({azimuth, elevation: degrees, zoom}) as a JPEG data URL, with its time label; or
        scene_error saying why there is none."""
        none = {"scene_image": None, "frame": 0, "n_frames": 1, "frame_label": ""}
        if key is None:
            return {**none, "scene_error": "no rollout chosen"}
        try:
            n, rid = views.parse_key(key, self.runs)
            if n not in self.ok:
                raise MusclegaitError(self.cards[n].get("error") or f"run {n} is not readable")
            view = self.scenes.get(self.runs[n], n, rid)
        except READ_ERRORS as exc:
            return {**none, "scene_error": " ".join(str(exc).split())}
        k = int(min(max(_number(frame, 0), 0), len(view.times) - 1))
        image = view.render(k, camera if isinstance(camera, dict) else {})
        return {"scene_image": image, "frame": k, "n_frames": len(view.times),
                "frame_label": f"t = {view.times[k]:.2f} s of {view.times[-1]:.2f} s",
                "scene_error": None}


class SceneView:
    """One rollout's scene in its own offscreen plotter, and its real-time frames."""

    def __init__(self, plotter, traj: dict, geometry: dict, rollout: int):
        self.plotter = plotter
        plotter.clear()
        self.scene = replay.Scene(plotter, geometry, traj, f"rollout {rollout}")
        self.times, self.samples = replay.frame_samples(traj["time"], PLAY_FPS)

    def render(self, k: int, camera: dict) -> str:
        self.scene.show(int(self.samples[k]), float(self.times[k]))
        cam = self.plotter.camera
        cam.Azimuth(_number(camera.get("azimuth"), 0.0, -360.0, 360.0))
        cam.Elevation(_number(camera.get("elevation"), 0.0, -80.0, 80.0))
        cam.OrthogonalizeViewUp()
        cam.Dolly(_number(camera.get("zoom"), 1.0, 0.3, 5.0))
        self.plotter.renderer.ResetCameraClippingRange()
        from PIL import Image
        self.plotter.render()
        pixels = self.plotter.screenshot(return_img=True)
        out = io.BytesIO()
        Image.fromarray(pixels).save(out, "JPEG", quality=JPEG_QUALITY)
        return "data:image/jpeg;base64," + base64.b64encode(out.getvalue()).decode()


class Scenes:
    """Up to `capacity` SceneViews, least recently used first out (its plotter is reused)."""

    def __init__(self, size, capacity: int):
        self.size, self.capacity = size, capacity
        self.views: OrderedDict = OrderedDict()
        self.spare: list = []

    def warm(self) -> None:
        """Make one plotter now (the first costs seconds: VTK's and EGL's start), not when the
        first tab asks for a frame."""
        if not self.spare and not self.views:
            self.spare.append(self._plotter())

    def _plotter(self):
        import pyvista as pv
        return pv.Plotter(off_screen=True, window_size=list(self.size))

    def get(self, run: Run, n: int, rollout: int) -> SceneView:
        key = (n, rollout)
        if key in self.views:
            self.views.move_to_end(key)
            return self.views[key]
        traj, geometry = replay.load(run, rollout)     # no body poses: says so, no plotter
        if self.spare:
            plotter = self.spare.pop()
        elif len(self.views) >= self.capacity:
            _, old = self.views.popitem(last=False)
            plotter = old.plotter
        else:
            plotter = self._plotter()
        try:
            view = SceneView(plotter, traj, geometry, rollout)
        except BaseException:
            plotter.close()
            raise
        self.views[key] = view
        return view

    def forget(self, n: int) -> None:
        """Drop the scenes of run `n` (its file changed or went bad)."""
        for key in [k for k in self.views if k[0] == n]:
            self.views.pop(key).plotter.close()


def build(paths, poll_s: float = 1.0, host: str = "127.0.0.1", allow_hosts=()):
    """The trame server for `paths` (checked run files), its page laid out and guarded
    (`storage.web.guard`: served to `host` and `allow_hosts` only), not started."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    from trame.app import get_server

    server = get_server("musclegait", client_type="vue3")
    title = "musclegait: " + ", ".join(Path(p).name for p in paths)
    guard.install(server, host, allow_hosts, title)
    b = Browser(server, paths, poll_s)
    s = server.state
    s.update(dict(cards=[], headers=[], rows=[], run_options=[], gen_options=[],
                  fail_options=[], convergence_fig={"data": [], "layout": {}}, default_key=None,
                  updated="", live_count=0, play_fps=PLAY_FPS, title=title,
                  trame__title=title, **page.VIEW_STATE))
    s.client_only(*page.VIEW_STATE)
    page.layout(server)
    server.trigger("mg_rollout")(b.rollout)
    server.trigger("mg_figure")(b.figure)
    server.trigger("mg_frame")(b.frame)
    with s:
        b.refresh()
    b.scenes.warm()
    server.controller.on_server_ready.add(
        lambda **_: asyncio.get_event_loop().create_task(b.poll()))
    return server, b


def _error_card(run: Run, exc) -> dict:
    return {"name": Path(run.path).name, "folder": str(Path(os.path.abspath(run.path)).parent),
            "path": run.path, "error": _message(exc, run), "live": False, "kind": None,
            "term_names": []}


def _message(exc, run: Run) -> str:
    text = " ".join(str(exc).split())
    return text if run.path in text else f"{run.path}: {text}"


def _number(v, default: float, lo: float = -math.inf, hi: float = math.inf) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return default
    return min(max(x, lo), hi) if math.isfinite(x) else default
