"""`musclegait plot RUN.h5 gaitcycle`: our strides' mean ± SD against the reference trial's
(storage.analysis.compare_run + plot_comparison), through the plot command's registry."""
import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.image import imread

from gaits.errors import MusclegaitError
from optimize.cli import main
from optimize.commands.plot import KINDS as CLI_KINDS
from storage import analysis, plots
from storage.reader import Run

matplotlib.use("Agg")

PANELS = [f"{name}_{side}" for name in analysis.PLOTTED for side in analysis.SIDES]


@pytest.fixture
def kept_figures(monkeypatch):
    """The figures plot_comparison closes, kept open for inspection."""
    kept, close = [], plt.close
    monkeypatch.setattr(plt, "close", kept.append)
    yield kept
    for fig in kept:
        close(fig)


def test_registered():
    assert "gaitcycle" in plots.KINDS and "gaitcycle" in CLI_KINDS
    assert "gaitcycle" not in plots.ROLLOUT_FIGURES        # matplotlib only, not the browser's


def test_command_writes_the_png_and_the_figure_holds_the_cycles(muscle_run, tmp_path, capsys,
                                                               kept_figures):
    png = tmp_path / "gc.png"
    assert main(["plot", str(muscle_run), "gaitcycle", "--rollout", "best", "--out", str(png)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {png}"
    assert len(kept_figures) == 1
    fig = kept_figures[0]
    w, h = np.round(fig.get_size_inches() * fig.dpi).astype(int)
    img = imread(png)
    assert img.shape[:2] == (h, w) and img.shape[2] in (3, 4)
    assert img[..., :3].std() > 0.05                          # not a blank page
    axes = fig.axes
    assert len(axes) == 6
    assert [ax.get_title().split(":")[0] for ax in axes] == PANELS
    assert "vs subject01_walk1_ik.mot" in fig._suptitle.get_text()
    for ax in axes:
        assert "% gait cycle" in ax.get_xlabel() or not ax.get_xlabel()
        curves = [ln for ln in ax.lines if len(ln.get_xdata()) == analysis.POINTS]
        assert [ln.get_label() for ln in curves] == ["ours (mean ± SD)", "reference"]
        np.testing.assert_allclose(curves[0].get_xdata(), np.linspace(0, 100, analysis.POINTS))
        toe_offs = [ln for ln in ax.lines if ln not in curves]   # axvlines: ours --, reference :
        assert [ln.get_linestyle() for ln in toe_offs] == ["--", ":"]
        for ln in toe_offs:
            assert 50 < ln.get_xdata()[0] < 75
        assert len(ax.collections) == 2                          # the ± SD bands
    # the same curves as compare's
    result = analysis.compare_run(muscle_run)
    c = result["curves"]["knee_angle"]["r"]
    np.testing.assert_allclose(axes[3].lines[0].get_ydata(), c["ours_mean"])
    np.testing.assert_allclose(axes[3].lines[1].get_ydata(), c["reference_mean"])


def test_library_function_and_default_name(muscle_run, tmp_path, monkeypatch, capsys):
    run = Run(str(muscle_run))
    out = plots.gaitcycle(run, run.best_id(), tmp_path / "lib.png",
                          reference=analysis.REFERENCE_IK)        # events from kinematics
    assert imread(out).ndim == 3
    monkeypatch.chdir(tmp_path)
    assert main(["plot", str(muscle_run), "gaitcycle"]) == 0
    assert (tmp_path / f"m56-rollout{run.best_id()}-gaitcycle.png").is_file()


def test_missing_channels_is_one_line(tmp_path, capsys):
    from optimize.simulation import simulate
    path = tmp_path / "com.h5"
    simulate("fWalk", 0.5, out=str(path), groups=("com",))
    assert main(["plot", str(path), "gaitcycle", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("musclegait plot: error:")
    assert "q_qd" in err and "contact" in err
    assert not (tmp_path / "x.png").exists()
    with pytest.raises(MusclegaitError, match="q_qd.*contact"):
        plots.gaitcycle(Run(str(path)), 0, tmp_path / "x.png")


def test_reference_grf_needs_reference(muscle_run, tmp_path, capsys):
    assert main(["plot", str(muscle_run), "gaitcycle", "--reference-grf",
                 str(analysis.REFERENCE_GRF), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--reference-grf needs --reference" in err


def test_unknown_kind_lists_gaitcycle(muscle_run, capsys):
    assert main(["plot", str(muscle_run), "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'gaitcycle'" in err and "'grf'" in err
