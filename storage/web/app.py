"""The `musclegait serve` page: a trame (Vue 3 + Vuetify) application over named run files.

Server side: trame keeps one shared state; the table, plots and 3D view are computed here from
`storage.web.views` and pushed to the page. Plots are plotly.js figures (trame-plotly); the 3D
replay is `storage.replay.Scene` in an offscreen PyVista plotter whose frames trame-vtk streams
as images (server rendering: the browser needs no WebGL, and a cluster node renders through
EGL). A poll task re-reads each file's committed-generation counter and refreshes the page
when it moves, so a run being written (SWMR) gains generations without a reload.

Only the trame client's and its widget modules' own asset folders are served over HTTP; run
files are read here, named in the page by their position in the served list.
"""
from __future__ import annotations

import asyncio
import os
import time
from pathlib import Path

from gaits.errors import MusclegaitError
from storage import replay
from storage.reader import Run
from storage.web import views

READ_ERRORS = (MusclegaitError, OSError, KeyError, ValueError)   # a file gone bad while served
PLAY_FPS = 20.0                 # replay frames per simulated second (real time)
VIEW_SIZE = (800, 608)


class Browser:
    """The served runs and the page state that depends on them."""

    def __init__(self, server, paths, poll_s: float = 1.0):
        self.server, self.state = server, server.state
        self.runs = [Run(p, locking=False) for p in paths]
        self.poll_s = poll_s
        self.committed: list = [None] * len(self.runs)
        self.ok: list[Run] = []
        self.scene = self.times = self.samples = None
        self.plotter = self.view = None
        self._play_task = None

    # ---- runs, table, convergence -------------------------------------------------------
    def refresh(self) -> None:
        """Re-read every run: cards, filters, table and convergence; keep the selection."""
        cards, ok = [], []
        for n, run in enumerate(self.runs):
            try:
                self.committed[n] = run.meta["committed_generations"]
                c = views.card(run)
                ok.append(n)
            except READ_ERRORS as exc:
                self.committed[n] = None
                c = {"name": Path(run.path).name, "path": run.path, "error": _message(exc, run)}
            cards.append(c)
        self.ok = ok
        s = self.state
        s.cards = cards
        s.headers = views.headers(cards)
        s.run_options = [{"title": cards[n]["name"], "value": n} for n in ok]
        healthy = [self.runs[n] for n in ok]
        try:
            opts = views.filter_options(healthy)
            s.gen_options, s.fail_options = opts["generations"], opts["failures"]
            s.convergence_fig = views.convergence(healthy)
        except READ_ERRORS as exc:
            s.convergence_fig = {"data": [], "layout": {"title": {"text": str(exc)}}}
        self.refresh_rows()
        s.updated = time.strftime("%H:%M:%S")
        if s.selected is None or self._key_run(s.selected) not in ok:
            s.selected = self._default_key()

    def refresh_rows(self) -> None:
        s = self.state
        rows = []
        for n in self.ok:
            if s.filter_run is not None and n != s.filter_run:
                continue
            try:
                rows += [{**r, "key": f"{n}:{r['id']}"} for r in
                         views.rows([self.runs[n]], s.filter_gen, s.filter_fail)]
            except READ_ERRORS as exc:
                s.cards = [*s.cards[:n], {**s.cards[n], "error": _message(exc, self.runs[n])},
                           *s.cards[n + 1:]]
        s.rows = rows

    def _default_key(self):
        """The best rollout of the first readable run that has one (as `show` defaults)."""
        for n in self.ok:
            try:
                return f"{n}:{self.runs[n].best_id()}"
            except READ_ERRORS:
                continue
        return None

    def _key_run(self, key):
        try:
            return views.parse_key(key, self.runs)[0]
        except MusclegaitError:
            return None

    async def poll(self) -> None:
        """Refresh when a file's committed-generation counter moves or its readability
        changes; reading never locks the writer out (storage.reader opens per call)."""
        while True:
            await asyncio.sleep(self.poll_s)
            now = []
            for run in self.runs:
                try:
                    now.append(run.meta["committed_generations"])
                except READ_ERRORS:
                    now.append(None)
            if now != self.committed:
                with self.state:
                    self.refresh()

    # ---- the chosen rollout: details, plots, 3D ------------------------------------------
    def select(self, key) -> None:
        s = self.state
        s.playing = False
        s.details, s.rollout_error, s.scene_error = None, None, None
        s.plot_kinds, s.rollout_fig = [], {"data": [], "layout": {}}
        s.n_frames, s.frame = 1, 0
        if key is None:
            self._clear_scene("no rollout chosen")
            return
        try:
            n, rid = views.parse_key(key, self.runs)
            run = self.runs[n]
            s.details = {**views.details(run, rid), "run": Path(run.path).name}
            kinds = s.cards[n].get("tabs") or []
            s.plot_kinds = kinds
            if not kinds:
                s.rollout_error = f"{Path(run.path).name} logged no trajectory channels to plot"
            if s.plot_kind not in kinds:
                s.plot_kind = kinds[0] if kinds else None
            self.show_plot()
            self.load_scene(run, rid)
        except READ_ERRORS as exc:
            s.rollout_error = str(exc)
            self._clear_scene(str(exc))

    def show_plot(self) -> None:
        s = self.state
        if s.details is None or s.plot_kind is None:
            return
        n, rid = views.parse_key(s.selected, self.runs)
        try:
            s.rollout_fig = views.rollout_figure(self.runs[n], rid, s.plot_kind)
        except READ_ERRORS as exc:
            s.rollout_error = str(exc)

    def load_scene(self, run: Run, rollout: int) -> None:
        try:
            traj, geometry = replay.load(run, rollout)
        except READ_ERRORS as exc:
            self._clear_scene(str(exc))
            return
        self.plotter.clear()
        self.scene = replay.Scene(self.plotter, geometry, traj, f"rollout {rollout}")
        self.times, self.samples = replay.frame_samples(traj["time"], PLAY_FPS)
        self.state.n_frames = len(self.times)
        self.show_frame(0)

    def _clear_scene(self, why: str) -> None:
        self.scene = None
        self.state.scene_error = why
        self.state.frame_label = ""
        if self.plotter is not None:
            self.plotter.clear()
            self.view.update()

    def show_frame(self, frame) -> None:
        if self.scene is None:
            return
        k = int(min(max(int(frame or 0), 0), len(self.times) - 1))
        self.scene.show(int(self.samples[k]), float(self.times[k]))
        self.state.frame_label = f"t = {self.times[k]:.2f} s of {self.times[-1]:.2f} s"
        self.view.update()

    def play(self, playing) -> None:
        if playing and (self._play_task is None or self._play_task.done()):
            if self.state.frame >= self.state.n_frames - 1:
                self.state.frame = 0
            self._play_task = asyncio.get_event_loop().create_task(self._play())

    async def _play(self) -> None:
        """Real time: the frame follows the wall clock, skipping frames when rendering lags."""
        start, first = time.monotonic(), self.state.frame
        while self.state.playing and self.scene is not None:
            await asyncio.sleep(1.0 / PLAY_FPS)
            with self.state:
                frame = first + int((time.monotonic() - start) * PLAY_FPS)
                if frame >= self.state.n_frames - 1:
                    self.state.frame, self.state.playing = self.state.n_frames - 1, False
                else:
                    self.state.frame = frame


def build(paths, poll_s: float = 1.0):
    """The trame server for `paths` (checked run files), its page laid out, not started."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv
    from trame.app import get_server

    from storage.web import page

    server = get_server("musclegait", client_type="vue3")
    b = Browser(server, paths, poll_s)
    s = server.state
    s.update(dict(cards=[], headers=[], rows=[], run_options=[], gen_options=[],
                  fail_options=[], filter_run=None, filter_gen=None, filter_fail=None,
                  selected=None, details=None, plot_kinds=[], plot_kind=None,
                  rollout_fig={"data": [], "layout": {}}, rollout_error=None,
                  convergence_fig={"data": [], "layout": {}}, scene_error=None,
                  frame=0, n_frames=1, frame_label="", playing=False, updated="",
                  title="musclegait: " + ", ".join(Path(p).name for p in paths)))
    b.plotter = pv.Plotter(off_screen=True, window_size=list(VIEW_SIZE))
    b.view = page.layout(server, b.plotter)

    s.change("selected")(lambda selected, **_: b.select(selected))
    s.change("plot_kind")(lambda **_: b.show_plot())
    s.change("filter_run", "filter_gen", "filter_fail")(lambda **_: b.refresh_rows())
    s.change("frame")(lambda frame, **_: b.show_frame(frame))
    s.change("playing")(lambda playing, **_: b.play(playing))
    with s:
        b.refresh()
    server.controller.on_server_ready.add(
        lambda **_: asyncio.get_event_loop().create_task(b.poll()))
    return server, b


def _message(exc, run: Run) -> str:
    text = str(exc)
    return text if run.path in text else f"{run.path}: {text}"
