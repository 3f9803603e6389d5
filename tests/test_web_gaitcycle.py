"""The web page's gait-cycle panel: hip / knee / ankle, both sides, our mean ± SD against the
shipped subject01 reference (`storage.analysis.compare_run`'s defaults), toe-offs marked; a
one-line message where a rollout has no gait cycle to show."""
import numpy as np
import pytest

from storage import analysis, plots, synthetic
from storage.reader import Run

pytest.importorskip("trame", reason="the web extra (trame) is not installed")
from storage.web import figures, views  # noqa: E402

PANELS = [(name, side) for name in analysis.PLOTTED for side in analysis.SIDES]
OURS, REF = "ours (mean ± SD)", "reference subject01_walk1_ik.mot (mean ± SD)"


def by_panel(fig: dict) -> list[dict]:
    """{trace name: trace} per subplot, in subplot order."""
    axes = sorted({t["xaxis"] for t in fig["data"]}, key=lambda a: int(a[1:] or 1))
    return [{t["name"]: t for t in fig["data"] if t["xaxis"] == a and t["name"]} for a in axes]


def test_panels_are_compare_runs_means(muscle_run):
    run = Run(muscle_run, locking=False)
    rid = run.best_id()
    result = analysis.compare_run(muscle_run, rid)
    assert "gaitcycle" in views.card(run)["tabs"] and "gaitcycle" not in plots.ROLLOUT_FIGURES
    fig = views.rollout_figure(run, rid, "gaitcycle")
    panels = by_panel(fig)
    assert len(panels) == 6
    titles = [a["text"] for a in fig["layout"]["annotations"]]
    pct = np.linspace(0, 100, 101)
    for (name, side), traces, title in zip(PANELS, panels, titles):
        c = result["curves"][name][side]
        assert title.startswith(f"<b>{name}_{side}: r ")
        for label, who in ((OURS, "ours"), (REF, "reference")):
            t = traces[label]
            assert len(t["x"]) == len(t["y"]) == 101
            np.testing.assert_allclose(t["x"], pct)
            np.testing.assert_allclose(np.array(t["y"], float), c[f"{who}_mean"], rtol=1e-12)
            assert traces[f"toe-off ({who})"]["x"] == [c[f"{who}_toe_off"]] * 2
        assert 0 < c["ours_toe_off"] < 100
    # the SD bands: lower edge then upper edge filled to it, before each mean
    name, side = PANELS[2]
    c = result["curves"][name][side]
    k = next(i for i, t in enumerate(fig["data"]) if t["xaxis"] == "x3" and t["name"] == OURS)
    lower, upper = fig["data"][k - 2], fig["data"][k - 1]
    np.testing.assert_allclose(lower["y"], c["ours_mean"] - c["ours_sd"])
    np.testing.assert_allclose(upper["y"], c["ours_mean"] + c["ours_sd"])
    assert upper["fill"] == "tonexty" and "fill" not in lower and not upper["showlegend"]
    assert fig["layout"]["xaxis5"]["title"]["text"].startswith("% gait cycle")
    # the same figure description draws with matplotlib too
    drawn = plots.draw(figures.gaitcycle_figure(run, rid), muscle_run.parent / "gc.png")
    assert drawn.stat().st_size > 0


def test_missing_channels_give_a_one_line_message(tmp_path):
    synthetic.write_run(tmp_path / "poses.h5", generations=1, per_generation=2,
                        groups=["body_poses", "com"])
    run = Run(tmp_path / "poses.h5")
    assert views.card(run)["tabs"] == ["joints", "gaitcycle"]     # joints from the body poses
    fig = views.rollout_figure(run, 0, "gaitcycle")
    message = fig["layout"]["meta"]["message"]
    assert fig["data"] == [] and "\n" not in message
    assert message == fig["layout"]["annotations"][0]["text"]
    assert "q_qd (or body_poses) and contact (or controller)" in message
    synthetic.write_run(tmp_path / "bare.h5", generations=1, per_generation=2, groups=[])
    assert views.card(Run(tmp_path / "bare.h5"))["tabs"] == []


def test_a_rollout_without_whole_strides_gives_a_message(tmp_path):
    from optimize.simulation import simulate
    path = tmp_path / "short.h5"
    simulate("fWalk", 1.5, out=str(path), groups=["q_qd", "contact"])
    fig = views.rollout_figure(Run(path), 0, "gaitcycle")
    message = fig["layout"]["meta"]["message"]
    assert fig["data"] == [] and "\n" not in message and "stride" in message
