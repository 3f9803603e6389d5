"""Joint angles come from what was logged: `.mot` coordinates from q, else from body poses, else
from the joint orientations alone; the joints plot from the body poses when the controller group
is not logged."""
import numpy as np
import pytest

from gaits.library import load_biped
from optimize.cli import main
from storage.interop import export, opensim_coords
from storage.reader import Run


@pytest.fixture(scope="module")
def fwalk(tmp_path_factory):
    path = tmp_path_factory.mktemp("poses") / "fwalk.h5"
    assert main(["simulate", "fWalk", "--duration", "0.3", "--out", str(path),
                 "--groups", "q_qd,body_poses,controller"]) == 0
    return path


def test_coordinates_from_body_poses_and_from_joint_orientations_equal_those_from_q(fwalk):
    run, lay = Run(fwalk), opensim_coords.layout(load_biped("bipV2"))
    tr, g = run.rollout(0).trajectory, run.geometry()
    from_q = opensim_coords.coordinates(lay, tr["q"])
    q = opensim_coords.q_from_poses(lay, g["body_names"], tr["body_pos"], tr["body_quat"])
    np.testing.assert_allclose(opensim_coords.coordinates(lay, q), from_q, rtol=0, atol=2e-5)
    # the ball joints' orientations from the poses are the logged ones (controller group)
    for k, j in enumerate(lay.joints[1:]):
        if j.type == "ball":
            jq, ours = tr["joint_quat"][:, k], q[:, j.q_start:j.q_start + 4]
            assert np.abs(np.abs((jq * ours).sum(-1)) - 1).max() < 1e-5      # q and -q agree


def test_mot_export_without_q_and_without_poses(tmp_path, capsys):
    out = tmp_path / "run.h5"
    assert main(["optimize", "--quiet", "--out", str(out), "--backend", "serial",
                 "--set", "duration=0.2", "--set", "driver.popsize=2", "--generations", "1",
                 "--set", 'logging.groups=["body_poses"]']) == 0
    mot = tmp_path / "best.mot"
    assert main(["export", str(out), "--rollout", "0", "--format", "mot", "--out", str(mot)]) == 0
    header, names, data = export.read_storage(mot)
    assert names[:3] == ["time", "pelvis_tilt", "pelvis_list"] and "knee_angle_l" in names
    assert data.shape[0] == int(header["nRows"]) > 1 and header["inDegrees"] == "yes"
    assert np.ptp(data[:, names.index("knee_angle_l")]) > 1.0          # degrees: the knee moves
    assert abs(data[0, names.index("pelvis_ty")] - 1.0) < 0.1          # metres


def test_joints_plot_without_the_controller_group_shows_the_angles_of_q(tmp_path):
    """The quickstart logs body poses, not the controller group: the joints plot derives the
    angles from the body poses; a hinge's curve must be its coordinate in q (simulator's own)."""
    import simkit
    from gaits.library import load_gait
    from storage import plots
    path, png = tmp_path / "poses.h5", tmp_path / "joints.png"
    assert main(["simulate", "fWalk", "--duration", "0.3", "--groups", "body_poses,q_qd",
                 "--out", str(path)]) == 0
    assert main(["plot", str(path), "joints", "--rollout", "0", "--out", str(png)]) == 0
    assert png.read_bytes().startswith(b"\x89PNG")
    fig = plots.joints_figure(Run(path), 0)           # what `plot` drew
    assert "targets not logged" in fig.title
    knee = next(p for p in fig.panels if p.title == "lKnee")
    (line,) = [ln for ln in knee.lines if ln.label == "x"]             # hinge about +x
    model = simkit.build(load_gait("fWalk"))
    q = Run(path).rollout(0).trajectory["q"]
    angle = np.degrees(q[:, model.q_index[model.joint_names.index("lKnee")].start])
    assert np.ptp(angle) > 5 and np.abs(line.y - angle).max() < 1e-3


def test_joint_angles_need_the_controller_or_body_poses_group(tmp_path, capsys):
    path = tmp_path / "com.h5"
    assert main(["simulate", "fWalk", "--duration", "0.1", "--groups", "com", "--out", str(path)]) == 0
    capsys.readouterr()
    for argv in (["plot", str(path), "joints", "--out", str(tmp_path / "j.png")],
                 ["export", str(path), "--rollout", "0", "--format", "mot",
                  "--out", str(tmp_path / "j.mot")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("need the controller or body_poses channel group" in err
                                          or "needs the q_qd, body_poses or controller group" in err)
    assert main(["plot", str(path), "muscles", "--out", str(tmp_path / "m.png")]) == 2
    assert "has no muscles (torque actuation)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["com.h5"]


def test_mot_from_joint_orientations_alone_has_no_pelvis_columns(fwalk, tmp_path):
    from storage.writer import RunWriter
    run = Run(fwalk)
    only = tmp_path / "joints.h5"
    with RunWriter.create(only, experiment_text="", seed=0, geometry=run.geometry(), param_names=[],
                          term_names=[], groups=["controller"], rate_hz=100.0,
                          meta={"gait": "fWalk"}) as w:
        w.write_generation(0, [run.rollout(0, ["phase", "stance", "joint_quat", "target_quat"])])
    mot = tmp_path / "j.mot"
    assert main(["export", str(only), "--format", "mot", "--out", str(mot)]) == 0
    _, names, data = export.read_storage(mot)
    lay = opensim_coords.layout(load_biped("bipV2"))
    assert names[1:] == lay.names[6:]
    full = opensim_coords.coordinates(lay, run.rollout(0, ["q"]).trajectory["q"])[:, 6:]
    np.testing.assert_allclose(data[:, 1:], np.degrees(full), atol=1e-3)
