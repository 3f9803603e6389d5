"""browse / show / plot / export / replay, end to end through `optimize.cli.main`."""
import json

import h5py
import numpy as np
import pytest

from optimize.cli import main
from storage import synthetic
from storage.interop.export import read_storage, rotation_vectors
from storage.reader import Run


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "run.h5"
    synthetic.write_run(path, generations=3, per_generation=4)
    return path


def cli(*argv) -> int:
    return main([str(a) for a in argv])


def test_browse_and_show(run_file, capsys):
    assert cli("browse", run_file, "--limit", 3) == 0
    text = capsys.readouterr().out
    assert "generations 3, rollouts 12" in text and "com_drop 3" in text
    assert cli("browse", run_file, run_file, "--json", "--sort", "id", "--limit", 0) == 0
    data = json.loads(capsys.readouterr().out)
    first = data["runs"][0]
    assert len(data["runs"]) == 2 and [r["id"] for r in first["rollouts"]] == list(range(12))
    best = first["summary"]["best_id"]
    assert best == Run(run_file).best_id()
    fitness = [r["fitness"] for r in json.loads(_out(capsys, "browse", run_file, "--json"))
               ["runs"][0]["rollouts"]]
    assert fitness == sorted(fitness)
    assert cli("show", run_file, "--rollout", "best", "--json") == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["id"] == best and set(shown["params"]) == {"kp", "kd"}
    assert shown["channels"]["body_pos"] == [100, 4, 3]
    assert cli("show", run_file, "--rollout", 2) == 0
    assert "failure: com_drop at 0.5 s" in capsys.readouterr().out


@pytest.mark.parametrize("kind", ["convergence", "joints", "torques", "muscles", "grf"])
def test_plots(run_file, tmp_path, kind):
    out = tmp_path / f"{kind}.svg" if kind == "grf" else tmp_path / f"{kind}.png"
    assert cli("plot", run_file, kind, "--out", out, "--rollout", 1) == 0
    head = out.read_bytes()[:200]
    assert head.startswith(b"\x89PNG") or b"<svg" in head


def test_export_sto_csv(run_file, tmp_path):
    sto, csv = tmp_path / "a.sto", tmp_path / "a.csv"
    rec = Run(run_file).rollout(4)
    assert cli("export", run_file, "--rollout", 4, "--format", "sto", "--out", sto) == 0
    header, names, data = read_storage(sto)
    assert header["inDegrees"] == "no" and names == ["time", "muscle0", "muscle1", "muscle2"]
    np.testing.assert_allclose(data[:, 1:], rec.trajectory["activation"], rtol=1e-7)
    assert cli("export", run_file, "--rollout", 4, "--channels", "foot_force", "stance",
               "--out", csv) == 0
    lines = csv.read_text().splitlines()
    assert lines[0].split(",")[:3] == ["time", "foot_force.left.x", "foot_force.left.y"]
    assert lines[0].endswith(",stance") and len(lines) == 101


def test_rotation_vectors():
    rv = np.array([[0.3, -0.2, 0.1], [0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    angle = np.linalg.norm(rv, axis=1, keepdims=True)
    axis = rv / np.where(angle > 0, angle, 1)
    quat = np.c_[np.cos(angle / 2), np.sin(angle / 2) * axis]
    np.testing.assert_allclose(rotation_vectors(quat), rv, atol=1e-12)
    np.testing.assert_allclose(rotation_vectors(-quat), rv, atol=1e-12)   # same rotation


def test_bad_input_is_one_line_and_writes_nothing(run_file, tmp_path, capsys):
    only_com = tmp_path / "com.h5"
    synthetic.write_run(only_com, generations=1, groups=["com"])
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    cases = [("browse", tmp_path / "missing.h5"), ("browse", tmp_path / "other.h5"),
             ("show", run_file, "--rollout", "worst"),
             ("plot", only_com, "joints", "--out", tmp_path / "x.png"),
             ("plot", run_file, "muscles", "--muscles", "nope", "--out", tmp_path / "x.png"),
             ("plot", run_file, "grf", "--out", tmp_path / "x.pdf"),
             ("export", run_file, "--rollout", 999, "--out", tmp_path / "x.csv"),
             ("export", only_com, "--format", "sto", "--out", tmp_path / "x.sto"),
             ("export", run_file, "--format", "mot", "--out", tmp_path / "x.mot"),  # no biped
             ("export", run_file, "--format", "mot", "--model", "bipV2", "--out", tmp_path / "x.mot"),
             ("export", run_file, "--format", "csv", "--model", "bipV2", "--out", tmp_path / "x.csv"),
             ("replay", only_com, "--out", tmp_path / "x.png"),
             ("replay", run_file, "--size", "100x100", "--out", tmp_path / "x.png")]
    for argv in cases:
        assert cli(*argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["com.h5", "other.h5"]


def test_replay_png_shows_the_biped_and_gif_has_every_frame(run_file, tmp_path):
    import imageio.v3 as iio
    import pyvista as pv
    from storage.replay import Scene, frame_samples
    png, gif = tmp_path / "a.png", tmp_path / "a.gif"
    assert cli("replay", run_file, "--rollout", 1, "--out", png, "--size", "320x240") == 0
    image = iio.imread(png)[..., :3]
    assert image.shape == (240, 320, 3)
    run = Run(run_file)
    pl = pv.Plotter(off_screen=True, window_size=[320, 240])
    scene = Scene(pl, run.geometry(), run.rollout(1).trajectory, "rollout 1")
    scene.show(0)
    for actor in [*scene.bodies, scene.muscle_actor, scene.com_marker, scene.arrow_actor]:
        actor.visibility = False                  # leaves the ground and the label
    empty = pl.screenshot(return_img=True)[..., :3]
    pl.close()
    changed = np.any(np.abs(image.astype(int) - empty.astype(int)) > 30, axis=-1).mean()
    assert changed > 0.01, changed                # the biped covers more than 1 % of the frame
    assert cli("replay", run_file, "--rollout", 1, "--out", gif, "--size", "160x128",
               "--fps", 12) == 0
    frames = iio.imread(gif, index=None)
    expected = len(frame_samples(run.rollout(1, ["time"]).trajectory["time"], 12)[0])
    assert frames.shape[:3] == (expected, 128, 160) and expected == 12


def test_replay_time_past_the_end_draws_the_last_frame_and_says_so(run_file, tmp_path, capsys):
    import imageio.v3 as iio
    end = float(Run(run_file).rollout(1, ["time"]).trajectory["time"][-1])
    last, past = tmp_path / "last.png", tmp_path / "past.png"
    size = ("--size", "160x128", "--rollout", 1)
    assert cli("replay", run_file, *size, "--time", end, "--out", last) == 0
    assert capsys.readouterr().err == ""
    assert cli("replay", run_file, *size, "--time", 100, "--out", past) == 0
    assert capsys.readouterr().err == ("musclegait replay: warning: --time 100 s is past the end "
                                       f"of rollout 1 (last sample at {end:.3f} s): drawing that "
                                       "last frame\n")
    assert np.array_equal(iio.imread(past), iio.imread(last))
    first = tmp_path / "first.png"
    assert cli("replay", run_file, *size, "--out", first) == 0
    assert not np.array_equal(iio.imread(first), iio.imread(last))   # the time does matter
    assert cli("replay", run_file, *size, "--time", 0.5, "--out", tmp_path / "a.gif") == 0
    assert "--time is for a PNG frame" in capsys.readouterr().err


def _out(capsys, *argv) -> str:
    assert cli(*argv) == 0
    return capsys.readouterr().out


def test_interactive_replay_has_a_time_slider(run_file, monkeypatch):
    import pyvista as pv
    from storage import replay
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    monkeypatch.setattr(pv, "OFF_SCREEN", True)    # no window here: show() renders offscreen
    moved = []

    def show(pl, *args, **kwargs):
        actors = [a for a in pl.actors.values() if hasattr(a, "user_matrix")]
        poses = lambda: [np.array(a.user_matrix) for a in actors]   # noqa: E731
        before = poses()
        slider = pl.widgets.slider_widgets[0]
        slider.GetRepresentation().SetValue(0.9)
        slider.InvokeEvent("InteractionEvent")
        moved.append(sum(not np.allclose(a, b) for a, b in zip(before, poses())))
        pl.close()

    monkeypatch.setattr(pv.Plotter, "show", show)
    replay.interactive(Run(run_file), 1, size=(320, 240))
    assert moved and moved[0] >= 4                  # the four bodies follow the slider
