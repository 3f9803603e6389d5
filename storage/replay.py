"""3D replay of a rollout with PyVista (imported lazily), from the run file alone.

Bodies are the stored geometry's spheres, capsules and boxes posed by `body_poses`; muscles
are lines between their via points coloured by activation (when logged); ground forces are
arrows at each foot's centre of pressure (`contact`); a marker shows the COM; the camera
follows the COM from the biped's left. Offscreen export (PNG, GIF, MP4) works headless
through EGL: no MSAA, one text actor updated in place, sizes multiple of 16.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from storage.outputs import atomic_output
from storage.reader import Run

SUFFIXES = (".png", ".gif", ".mp4")
NEWTONS_PER_M = 1000.0              # ground-force arrow length scale
CAMERA_OFFSET = np.array([4.4, 0.6, 2.0])   # from the followed point: left side, a bit ahead


def frame_samples(time: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times k/fps from the first sample to the last, and the nearest sample of each."""
    times = time[0] + np.arange(int(np.floor((time[-1] - time[0]) * fps + 1e-9)) + 1) / fps
    idx = np.clip(np.searchsorted(time, times), 0, len(time) - 1)
    prev = np.clip(idx - 1, 0, None)
    idx = np.where(np.abs(time[prev] - times) <= np.abs(time[idx] - times), prev, idx)
    return times, idx


def png_time(run: Run, rollout: int, at: float) -> tuple[float, str | None]:
    """The time of the PNG frame asked for at `at`: `at` itself, or the last logged sample when
    `at` lies past it, with a one-line warning saying so."""
    rec = run.rollout(rollout, ["time"])
    if rec.trajectory is None or at <= rec.trajectory["time"][-1]:
        return at, None                   # (no trajectory: render says so)
    end = float(rec.trajectory["time"][-1])
    return end, (f"--time {at:g} s is past the end of rollout {rec.id} (last sample at "
                 f"{end:.3f} s): drawing that last frame")


def render(run: Run, rollout: int, out, *, fps: float = 30.0, size=(800, 608),
           at: float = 0.0) -> Path:
    """Write a PNG (the frame at time `at`), GIF or MP4 (real time at `fps`) offscreen."""
    _check_size(size)
    if not fps > 0:
        raise MusclegaitError(f"--fps must be positive, got {fps}")
    out = Path(out)
    traj, geometry = load(run, rollout)
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv
    with atomic_output(out, SUFFIXES) as tmp:
        pl = pv.Plotter(off_screen=True, window_size=list(size))
        try:
            scene = Scene(pl, geometry, traj, f"rollout {rollout}")
            if tmp.suffix == ".png":
                scene.show(int(np.argmin(np.abs(traj["time"] - at))))
                pl.screenshot(str(tmp))
            else:
                if tmp.suffix == ".gif":
                    pl.open_gif(str(tmp), fps=fps, subrectangles=True)
                else:
                    pl.open_movie(str(tmp), framerate=fps, quality=6)
                for t, k in zip(*frame_samples(traj["time"], fps)):
                    scene.show(k, t)
                    pl.write_frame()
        finally:
            pl.close()
    return out


def interactive(run: Run, rollout: int, *, size=(1024, 768)) -> None:
    """A window with a time slider (needs a display)."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise MusclegaitError("no display for an interactive window; use --out FILE.mp4|.gif|.png")
    traj, geometry = load(run, rollout)
    import pyvista as pv
    pl = pv.Plotter(window_size=list(size), title=f"musclegait replay: {run.path}")
    scene = Scene(pl, geometry, traj, f"rollout {rollout}")
    t = traj["time"]
    scene.show(0)
    pl.add_slider_widget(lambda v: scene.show(int(np.argmin(np.abs(t - v)))), [t[0], t[-1]],
                         value=t[0], title="time (s)", fmt="%.2f", pointa=(0.3, 0.92),
                         pointb=(0.95, 0.92), interaction_event="always")
    pl.show()


class Scene:
    """Actors of one rollout in a plotter; `show(k)` poses them for sample k.

    traj: time (T,), body_pos (T, nb, 3), body_quat (T, nb, 4); optional activation (T, nm),
    foot_force / foot_cop (T, 2, 3), com (T, 3).
    """

    def __init__(self, pl, geometry: dict, traj: dict, label: str):
        import pyvista as pv
        self.pl, self.g, self.traj, self.label = pl, geometry, traj, label
        pl.ren_win.SetMultiSamples(0)
        pl.set_background("white")
        mass = geometry["body_mass"]
        self.com = traj["com"] if "com" in traj else (
            np.einsum("tbi,b->ti", traj["body_pos"], mass) / mass.sum())
        mid = self.com[:, [0, 2]].mean(0)
        reach = np.ptp(self.com[:, [0, 2]], axis=0).max() + 20.0
        pl.add_mesh(pv.Plane(center=(mid[0], 0, mid[1]), direction=(0, 1, 0), i_size=reach,
                             j_size=reach, i_resolution=int(reach), j_resolution=int(reach)),
                    color="#eeeeee", show_edges=True, edge_color="#bbbbbb", lighting=False)
        self.bodies = [pl.add_mesh(_body_mesh(pv, geometry, b), color="#d9b38c",
                                   smooth_shading=True)
                       for b in range(len(geometry["body_names"]))]
        self.muscles = self.muscle_actor = None
        if len(geometry["muscle_names"]):
            starts, counts = geometry["muscle_via_start"], geometry["muscle_via_count"]
            lines = [[2, s + i, s + i + 1] for s, c in zip(starts, counts) for i in range(c - 1)]
            self.owner = np.repeat(np.arange(len(counts)), np.maximum(counts - 1, 0))
            self.muscles = pv.PolyData(np.zeros((len(geometry["via_body"]), 3)),
                                       lines=np.array(lines, dtype=np.int64).ravel())
            if "activation" in traj:
                self.muscles.cell_data["activation"] = np.zeros(len(lines))
                self.muscle_actor = pl.add_mesh(
                    self.muscles, scalars="activation", cmap="coolwarm", clim=[0, 1],
                    line_width=4, scalar_bar_args={"title": "activation", "vertical": True,
                                                  "position_x": 0.9, "position_y": 0.3,
                                                  "height": 0.5, "width": 0.05})
            else:
                self.muscle_actor = pl.add_mesh(self.muscles, color="#b22222", line_width=4)
        self.arrows = pv.Arrow()
        self.arrow_actor = pl.add_mesh(self.arrows, color="#2e8b57")
        self.arrow_actor.visibility = False
        self.com_marker = pl.add_mesh(pv.Sphere(radius=0.035), color="#1f3fbf")
        self.text = pl.add_text("", position=(10, pl.window_size[1] - 26), font_size=11,
                                color="black")
        corner = self.text.GetPositionCoordinate()     # stays top left when the window resizes
        corner.SetCoordinateSystemToNormalizedViewport()
        corner.SetValue(10 / pl.window_size[0], 1 - 26 / pl.window_size[1])
        self.height = 0.85 * float(self.com[0, 1])      # camera aim: a little below the COM

    def show(self, k: int, t: float | None = None) -> None:
        """Pose every actor for sample k; the label shows time t (default: the sample's)."""
        import pyvista as pv
        tr = self.traj
        pos, rot = tr["body_pos"][k].astype(float), _matrices(tr["body_quat"][k].astype(float))
        for b, actor in enumerate(self.bodies):
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = rot[b], pos[b]
            actor.user_matrix = m
        if self.muscles is not None:
            vb = self.g["via_body"]
            self.muscles.points = pos[vb] + np.einsum("vij,vj->vi", rot[vb], self.g["via_offset"])
            if "activation" in tr:
                self.muscles.cell_data["activation"] = tr["activation"][k][self.owner]
        if "foot_force" in tr:
            arrows = [pv.Arrow(start=c, direction=f, scale=float(np.linalg.norm(f)) / NEWTONS_PER_M)
                      for f, c in zip(tr["foot_force"][k].astype(float), tr["foot_cop"][k])
                      if np.linalg.norm(f) > 1.0]
            if arrows:
                self.arrows.copy_from(pv.merge(arrows))
            self.arrow_actor.visibility = bool(arrows)
        com = self.com[k]
        self.com_marker.position = com
        focus = np.array([com[0], self.height, com[2]])
        self.pl.camera.focal_point = focus
        self.pl.camera.position = focus + CAMERA_OFFSET
        self.pl.camera.up = (0.0, 1.0, 0.0)
        self.text.SetInput(f"{self.label}   t = {tr['time'][k] if t is None else t:.2f} s")


def load(run: Run, rollout: int) -> tuple[dict, dict]:
    """The trajectory channels the scene shows (body poses, activation, contact, COM) and the
    geometry; MusclegaitError when the run did not log body poses."""
    logged = run.meta["channels"]
    if "body_pos" not in logged:
        raise MusclegaitError(f"{run.path}: replay needs the body_poses channel group, which "
                              "this run did not log")
    extra = [c for c in ("activation", "foot_force", "foot_cop", "com") if c in logged]
    rec = run.rollout(rollout, ["body_pos", "body_quat", *extra])
    if rec.trajectory is None:
        raise MusclegaitError(f"{run.path}: rollout {rec.id} has no logged trajectory")
    return rec.trajectory, run.geometry()


def _check_size(size) -> None:
    w, h = size
    if w <= 0 or h <= 0 or w % 16 or h % 16:
        raise MusclegaitError(f"--size {w}x{h}: width and height must be positive multiples of "
                              f"16 (e.g. {max(16, -(-w // 16) * 16)}x{max(16, -(-h // 16) * 16)})")


def _body_mesh(pv, g: dict, body: int):
    """The union of a body's shapes in its own frame (a small sphere when it has none)."""
    parts = []
    for i in np.flatnonzero(g["shape_body"] == body):
        kind, a, b, r = g["shape_kind"][i], g["shape_a"][i], g["shape_b"][i], g["shape_radius"][i]
        length = float(np.linalg.norm(b - a))
        if kind == "box":
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            parts.append(pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])))
        elif kind == "capsule" and length > 0:
            parts.append(pv.Capsule(center=(a + b) / 2, direction=b - a, radius=r,
                                    cylinder_length=length, resolution=20))
        else:
            parts.append(pv.Sphere(radius=r, center=a, theta_resolution=20, phi_resolution=12))
    return pv.merge(parts) if parts else pv.Sphere(radius=0.02)


def _matrices(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (w, x, y, z) -> (n, 3, 3) rotation matrices (local to world)."""
    w, x, y, z = (q / np.linalg.norm(q, axis=-1, keepdims=True)).T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                    axis=-1).reshape(-1, 3, 3)
