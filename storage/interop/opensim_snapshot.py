"""A picture of a motion on an OpenSim model, as OpenSim itself places and decorates it.

OpenSim's own visualizer needs a window, so this asks the model for its decorations (the
geometry its GUI draws: body shapes, contact spheres, muscle paths) at a few frames of a `.mot`
and renders them offscreen with PyVista, the poses side by side in one image, on a ground plane.

    python -m storage.interop.opensim_snapshot MODEL.osim MOTION.mot OUT.png [--frames 5]
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from storage.outputs import atomic_output, check_output


def snapshot(model_path, motion_path, out, frames: int = 5, size=(1200, 480)) -> Path:
    """Render `frames` evenly spaced frames of the motion on the model into a PNG (size: pixels,
    multiples of 16 for EGL)."""
    for path, suffix in ((model_path, ".osim"), (motion_path, ".mot")):
        if Path(path).suffix != suffix or not Path(path).is_file():
            raise MusclegaitError(f"{path}: no such {suffix} file")
    check_output(out, (".png",))
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")     # headless
    import opensim as osim
    import pyvista as pv
    model = osim.Model(str(model_path))
    state = model.initSystem()
    table = osim.TimeSeriesTable(str(motion_path))
    plotter = pv.Plotter(off_screen=True, window_size=list(size))
    try:
        _draw(osim, pv, plotter, model, state, table, frames)
        with atomic_output(out, (".png",)) as tmp:
            plotter.screenshot(str(tmp))
    finally:
        plotter.close()
    return Path(out)


def _draw(osim, pv, plotter, model, state, table, frames):
    labels = list(table.getColumnLabels())
    degrees = table.getTableMetaDataAsString("inDegrees") == "yes"
    cs = model.getCoordinateSet()
    rotational = [cs.get(n).getMotionType() == osim.Coordinate.Rotational for n in labels]
    plotter.set_background("white")
    rows = np.linspace(0, table.getNumRows() - 1, frames).round().astype(int)
    for row in rows:
        values = np.array([table.getRowAtIndex(int(row))[i] for i in range(len(labels))])
        for name, v, rot in zip(labels, values, rotational):
            cs.get(name).setValue(state, float(np.radians(v) if degrees and rot else v), False)
        model.realizePosition(state)
        for mesh, color in _decorations(osim, model, state):
            plotter.add_mesh(mesh, color=color, smooth_shading=True)
    lo, hi = np.array(plotter.bounds).reshape(3, 2).T
    plotter.add_mesh(pv.Plane(center=((lo[0] + hi[0]) / 2, 0.0, (lo[2] + hi[2]) / 2), direction=(0, 1, 0),
                              i_size=hi[2] - lo[2] + 1, j_size=hi[0] - lo[0] + 1), color=(0.85, 0.85, 0.85))
    centre = (lo + hi) / 2                           # from the biped's right: forward is to the right
    span = float(np.max(hi - lo))
    plotter.camera_position = [tuple(centre + (-1.5 * span, 0.3 * span, 0.0)), tuple(centre), (0, 1, 0)]


def _decorations(osim, model, state):
    """(PyVista mesh in ground, RGB) of every decoration OpenSim generates for the state."""
    import pyvista as pv
    found = osim.ArrayDecorativeGeometry()
    for fixed in (True, False):
        model.generateDecorations(fixed, model.getDisplayHints(), state, found)
    frames = [model.getGround()] + [model.getBodySet().get(i) for i in range(model.getNumBodies())]
    by_index = {int(f.getMobilizedBodyIndex()): f for f in frames}
    out = []

    def place(g, mesh):
        X_body = by_index[g.getBodyId()].getTransformInGround(state)
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = _rotation(X_body.R()) @ _rotation(g.getTransform().R()), \
            _vec(X_body.p()) + _rotation(X_body.R()) @ _vec(g.getTransform().p())
        color = _vec(g.getColor())
        out.append((mesh.transform(M, inplace=False), color if (color >= 0).all() else (0.7, 0.7, 0.7)))

    class Collect(osim.DecorativeGeometryImplementation):
        def implementSphereGeometry(self, g):
            place(g, pv.Sphere(radius=g.getRadius()))

        def implementBrickGeometry(self, g):
            if g.getBodyId() == 0:             # the ground half-space's patch: a plane instead
                return
            h = _vec(g.getHalfLengths())
            place(g, pv.Box((-h[0], h[0], -h[1], h[1], -h[2], h[2])))

        def implementCylinderGeometry(self, g):
            place(g, pv.Cylinder(direction=(0, 1, 0), radius=g.getRadius(), height=2 * g.getHalfHeight()))

        def implementLineGeometry(self, g):
            place(g, pv.Tube(pointa=_vec(g.getPoint1()), pointb=_vec(g.getPoint2()), radius=0.006))

        # drawn by nothing here: frames, text, meshes from files, ...
        def implementPointGeometry(self, g): pass
        def implementFrameGeometry(self, g): pass
        def implementTextGeometry(self, g): pass
        def implementMeshGeometry(self, g): pass
        def implementMeshFileGeometry(self, g): pass
        def implementArrowGeometry(self, g): pass
        def implementTorusGeometry(self, g): pass
        def implementConeGeometry(self, g): pass
        def implementEllipsoidGeometry(self, g): pass
        def implementCircleGeometry(self, g): pass

    visitor = Collect()
    for i in range(found.size()):
        found.getElt(i).implementGeometry(visitor)
    return out


def _vec(v) -> np.ndarray:
    return np.array([v.get(i) for i in range(3)])


def _rotation(R) -> np.ndarray:
    return np.array([[R.get(i, j) for j in range(3)] for i in range(3)])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model", metavar="MODEL.osim")
    p.add_argument("motion", metavar="MOTION.mot")
    p.add_argument("out", metavar="OUT.png")
    p.add_argument("--frames", type=int, default=5)
    args = p.parse_args(argv)
    try:
        print(f"wrote {snapshot(args.model, args.motion, args.out, args.frames)}")
    except MusclegaitError as exc:
        print(f"opensim_snapshot: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
