"""What `musclegait serve` shows, without a browser: the page's data against the run file, the
plotly figures against the trajectories, bad input, and reads that never lock a writer out."""
import socket
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from gaits.errors import MusclegaitError
from optimize.cli import main
from storage import plots, synthetic
from storage.interop.export import rotation_vectors
from storage.reader import Run, _open_file

pytest.importorskip("trame", reason="the web extra (trame) is not installed")
from storage.web import figures, views  # noqa: E402


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("web")
    synthetic.write_run(d / "all.h5", generations=3, per_generation=4)
    synthetic.write_run(d / "poses.h5", generations=2, per_generation=3,
                        groups=["body_poses", "com"], term_names=["speed"])
    return [Run(d / "all.h5"), Run(d / "poses.h5")]


def test_rows_are_the_browse_table_filtered(runs):
    all_rows = views.rows(runs)
    assert len(all_rows) == 12 + 6
    assert {r["key"] for r in all_rows} == {f"{n}:{i}" for n, run in enumerate(runs)
                                           for i in run.rollouts()["id"]}
    fit = [r["fitness"] for r in all_rows if r["run"] == "all.h5"]
    assert fit == sorted(fit)
    g2 = views.rows(runs, generation=2)               # the page numbers generations from 1
    assert sorted((r["run"], r["id"]) for r in g2) == sorted(
        [("all.h5", i) for i in runs[0].rollouts(generation=1)["id"]]
        + [("poses.h5", i) for i in runs[1].rollouts(generation=1)["id"]])
    assert {r["generation"] for r in g2} == {2}
    failed = views.rows(runs, failure="com_drop")
    assert failed and all(r["failure"] == "com_drop" for r in failed)
    ok = views.rows(runs, failure=views.NOT_FAILED)
    assert len(ok) + len(failed) == len(all_rows) and all(r["failure"] == "-" for r in ok)
    only = views.rows(runs, only_run=1)
    assert {r["run"] for r in only} == {"poses.h5"} and "term:speed" in only[0]
    heads = [h["key"] for h in views.headers([views.card(r) for r in runs])]
    assert heads[-3:] == ["term:effort", "term:tracking", "term:speed"]
    assert views.filter_options(runs) == {"generations": [1, 2, 3],
                                          "failures": ["(none)", "com_drop"]}


def test_card_is_the_run_summary(runs):
    c = views.card(runs[0])
    m = runs[0].meta
    assert (c["generations"], c["rollouts"], c["seed"]) == (3, 12, m["seed"])
    failed = int(np.sum(runs[0].rollouts()["failure"] == "com_drop"))
    assert c["best_id"] == runs[0].best_id() and c["failures_text"] == f"com_drop {failed}"
    assert c["experiment_text"] == m["experiment_text"] and "h5py" in c["software"]
    assert c["plot_kinds"] == ["joints", "torques", "grf", "muscles", "metabolics", "reflexes"]
    assert views.card(runs[1])["plot_kinds"] == []


def test_keys_name_runs_by_position_only(runs):
    assert views.parse_key("1:4", runs) == (1, 4)
    for bad in ("2:0", "-1:0", "../../etc/passwd", str(runs[0].path), "0:x", None):
        with pytest.raises(MusclegaitError):
            views.parse_key(bad, runs)


def test_plotly_figure_carries_the_trajectories(runs):
    rec = runs[0].rollout(5)
    fig = views.rollout_figure(runs[0], 5, "grf")
    left_vertical = [t for t in fig["data"] if t["name"] == "left" and t["yaxis"] == "y2"]
    np.testing.assert_allclose(left_vertical[0]["y"], rec.trajectory["foot_force"][:, 0, 1],
                               rtol=1e-6)
    np.testing.assert_allclose(left_vertical[0]["x"], rec.trajectory["time"])
    assert [a["text"] for a in fig["layout"]["annotations"]] == [
        "<b>lateral x</b>", "<b>vertical y</b>", "<b>forward z</b>"]
    assert all(fig["layout"][f"xaxis{i}"]["matches"] == "x" for i in (2, 3))
    joints = views.rollout_figure(runs[0], 5, "joints")
    want = np.degrees(rotation_vectors(rec.trajectory["joint_quat"]))[:, 0, 0]
    np.testing.assert_allclose(joints["data"][0]["y"], want, rtol=1e-6, atol=1e-9)
    dashed = [t for t in joints["data"] if t["line"]["dash"] == "dash"]
    assert dashed and not any(t["showlegend"] for t in dashed)       # targets: no legend entry
    muscles = views.rollout_figure(runs[0], 5, "muscles")
    names = {t["name"] for t in muscles["data"]}
    assert names == {"desired activation", "excitation", "activation",       # and the fibres group's
                     "l_CE/l_opt", "v_CE/l_opt", "pennation", "strain %", "force kN"}
    assert muscles["layout"]["yaxis"]["range"] == [-0.05, 1.05]
    strain = [t for t in muscles["data"] if t["name"] == "strain %"][0]
    np.testing.assert_allclose(strain["y"], 100 * rec.trajectory["tendon_strain"][:, 0], rtol=1e-6)


def test_convergence_figure_matches_generations_and_nan_becomes_null(runs):
    fig = views.convergence(runs)
    g = runs[0].generations()
    best = [t for t in fig["data"] if t["name"] == "all best"][0]
    assert best["y"] == np.fmin.accumulate(g["best_fitness"]).tolist()
    spec = plots.Figure("t", [plots.Panel("p", "", [plots.Line(np.arange(3.0),
                                                              np.array([1.0, np.nan, 2.0]),
                                                              "a", "C1")])], 1)
    trace = figures.plotly_figure(spec)["data"][0]
    assert trace["y"] == [1.0, None, 2.0] and trace["line"]["color"] == figures.TAB10[1]


def test_a_lock_free_reader_never_blocks_a_writer(runs, tmp_path):
    """The page's reads do not take HDF5's file lock: a writer opening the file at that very
    moment (create, resume) still gets it; a locked read would make it fail."""
    path = tmp_path / "w.h5"
    synthetic.write_run(path, generations=1, per_generation=2, groups=[])
    resume = ("import sys\nfrom storage.writer import RunWriter\n"
              "try:\n    RunWriter.open_append(sys.argv[1]).close(); print('ok')\n"
              "except Exception as e:\n    print(e)")
    outcome = {}
    for locking in (True, False):
        with _open_file(str(path), locking):
            outcome[locking] = subprocess.run([sys.executable, "-c", resume, str(path)],
                                              capture_output=True, text=True).stdout.strip()
    assert outcome[False] == "ok"
    assert outcome[True] != "ok"                   # what the lock-free read avoids


def test_serve_bad_input_is_one_line_and_exit_2(runs, tmp_path, capsys):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        cases = [((tmp_path / "missing.h5",), "no such run file"),
                 ((foreign,), "not a musclegait run file"),
                 ((tmp_path,), f"{tmp_path} is a directory; serve takes run files"),
                 ((runs[0].path, "--port", port), f"port {port} on 127.0.0.1 is in use"),
                 ((runs[0].path, "--port", 70000), "--port must be in 0..65535"),
                 ((runs[0].path, "--poll", 0), "--poll must be positive")]
        for argv, message in cases:
            assert main(["serve", *map(str, argv)]) == 2
            err = capsys.readouterr().err
            assert message in err and err.count("\n") == 1, err
    # serving to the network is said, in one line, before anything else
    assert main(["serve", str(runs[0].path), "--host", "0.0.0.0", "--port", "70000"]) == 2
    warning, error = capsys.readouterr().err.splitlines()
    assert warning.startswith("musclegait serve: warning: --host 0.0.0.0 serves the page to "
                              "the network") and "--port must be in 0..65535" in error


def write_simulation(path, groups=("body_poses", "com", "contact")):
    """A run file as `musclegait simulate --out` writes it: one rollout, no parameters, no
    objective terms, fitness 0, meta command "simulate"."""
    from storage.writer import RunWriter
    g = synthetic.fake_geometry()
    with RunWriter.create(path, experiment_text="# musclegait simulate fWalk\n", seed=0,
                          geometry=g, param_names=[], term_names=[], groups=list(groups),
                          rate_hz=50.0, meta={"command": "simulate", "gait": "fWalk"}) as w:
        recs = synthetic.records(0, 1, g, list(groups), 50.0, n_params=0, term_names=[])
        for r in recs:
            r.fitness = 0.0
        w.write_generation(0, recs)
    return Run(path)


def test_generations_are_numbered_from_1_as_the_progress_line(runs):
    """`musclegait optimize` prints "gen 3/3" for the third generation: so does the page."""
    stored = runs[0].rollouts()
    rows = {r["id"]: r for r in views.rows(runs[:1])}
    assert all(rows[int(x["id"])]["generation"] == int(x["generation"]) + 1 for x in stored)
    rid = int(stored["id"][0])
    assert views.details(runs[0], rid)["generation"] == int(stored["generation"][0]) + 1
    best = [t for t in views.convergence(runs)["data"] if t["name"] == "all best"][0]
    assert best["x"] == [1.0, 2.0, 3.0]


def test_simulations_are_apart_from_optimizations(runs, tmp_path):
    sim = write_simulation(tmp_path / "sim.h5")
    assert views.is_simulation(sim) and not views.is_simulation(runs[0])
    # not in the convergence plot: its fitness 0 would turn the log scale off
    wide = views.convergence([runs[0], sim])
    assert [t["name"] for t in wide["data"]] == [t["name"] for t in views.convergence(
        [runs[0]])["data"]]
    alone = views.convergence([sim])
    assert alone["data"] == [] and "sim.h5 is a simulation" in alone["layout"]["meta"]["message"]
    # its row has no fitness (it sorts after the optimizations'), its card says what it is
    (row,) = views.rows([sim])
    assert row["fitness"] is None and row["generation"] == 1
    c = views.card(sim)
    assert c["kind"] == "simulation" and views.card(runs[0])["kind"] == "optimization"
    assert c["simulation_text"] == "musclegait simulate fWalk: 1.00 s simulated, no failure"
    # no empty "params:" / "terms:" lines: the page shows them only when there are some
    d = views.details(sim, 0)
    assert d["params_text"] == "" and d["terms_text"] == "" and d["fitness"] is None
    assert views.details(runs[0], 0)["params_text"].startswith("kp = ")
    # a fresh tab opens on an optimization's best rollout, not on the simulation
    assert views.default_key([sim, runs[0]], [0, 1]) == f"1:{runs[0].best_id()}"


def test_joints_tab_from_body_poses_alone(runs):
    """As `musclegait plot RUN joints` does, without the controller group."""
    run = runs[1]                                     # body_poses and com only
    assert "joint_quat" not in run.meta["channels"]
    assert views.card(run)["tabs"] == ["joints", "gaitcycle"]
    fig = views.rollout_figure(run, 0, "joints")
    assert "from body poses" in fig["layout"]["title"]["text"] and fig["data"]
    want = plots.joints_figure(run, 0).panels[0].lines[0].y
    np.testing.assert_allclose(np.array(fig["data"][0]["y"], float), want, rtol=1e-6)


def test_card_subtitle_is_the_folder_not_the_name_again(runs, monkeypatch):
    folder = Path(runs[0].path).parent
    monkeypatch.chdir(folder)
    c = views.card(Run("all.h5"))                     # served by a relative path
    assert (c["name"], c["folder"]) == ("all.h5", str(folder))


def test_live_only_while_a_writer_has_the_file(runs, tmp_path):
    """The "live" marks: a finished file is not live; one a writer has open (SWMR) is."""
    from storage.writer import RunWriter
    assert views.card(runs[0])["live"] is False
    path = tmp_path / "live.h5"
    synthetic.write_run(path, generations=1, per_generation=2, groups=[])
    run = Run(path)
    assert not views.being_written(run)
    w = RunWriter.open_append(path)
    try:
        assert views.being_written(run)
    finally:
        w.close()
    assert not views.being_written(run)


def test_what_cannot_be_drawn_says_why_instead_of_blank_axes(runs, tmp_path):
    cards = [views.card(r) for r in runs]
    bad = views.figure_view(runs, "0:0", "no-such-plot")
    assert bad["rollout_fig"]["data"] == [] and "unknown plot" in bad["rollout_error"]
    assert "unknown plot" in bad["rollout_fig"]["layout"]["meta"]["message"]
    broken = {**cards[1], "error": "poses.h5: damaged or truncated HDF5 file"}
    v = views.rollout_view(runs, [cards[0], broken], "1:0", "joints")
    assert v["details"] is None and "damaged" in v["rollout_error"]
    assert "damaged" in v["rollout_fig"]["layout"]["meta"]["message"]
    assert views.rollout_view(runs, cards, "7:0")["rollout_error"] == "no run number 7"
    assert views.convergence([])["layout"]["meta"]["message"] == "no readable run file"
    ok = views.rollout_view(runs, cards, "0:5", "grf")
    assert ok["rollout_error"] is None and ok["plot_kind"] == "grf" and ok["details"]["id"] == 5
    assert views.figure_view(runs, "0:5", "grf")["rollout_fig"] == views.rollout_figure(
        runs[0], 5, "grf")
    synthetic.write_run(tmp_path / "bare.h5", generations=1, per_generation=1, groups=[])
    bare = Run(tmp_path / "bare.h5")
    v = views.rollout_view([bare], [views.card(bare)], "0:0", "joints")
    assert v["plot_kind"] is None
    assert v["rollout_error"] == "bare.h5 logged no trajectory channels to plot"
    assert views.rollout_view(runs, cards, "0:5", "gone")["plot_kind"] == "joints"


def test_y_axis_titles_leave_the_gaps_between_columns_to_tick_labels():
    """At 800 px a title left of the second column's axis overlapped the first column's
    panel: only the first column carries y titles; another unit goes into its panel's title."""
    line = plots.Line(np.arange(3.0), np.arange(3.0), "a", "C0")
    spec = plots.Figure("t", [plots.Panel(f"p{i}", unit, [line]) for i, unit in
                              enumerate(["N m", "N m", "N", "N m"])], 3)
    layout = figures.plotly_figure(spec)["layout"]
    assert layout["yaxis"]["title"]["text"] == "N m" and layout["yaxis4"]["title"]["text"] == "N m"
    assert "title" not in layout["yaxis2"] and "title" not in layout["yaxis3"]
    assert [a["text"] for a in layout["annotations"]] == ["<b>p0</b>", "<b>p1</b>",
                                                          "<b>p2 (N)</b>", "<b>p3</b>"]


def test_generation_ticks_are_whole_numbers_without_crowding(runs):
    """One tick per generation for a few; for 60 they overlapped into an unreadable band."""
    assert views.convergence(runs)["layout"]["xaxis"]["dtick"] == 1
    line = plots.Line(np.arange(1.0, 61.0), np.ones(60), "best", "C0")
    many = figures.plotly_figure(plots.Figure("c", [plots.Panel("", "", [line])], 1,
                                              integer_x=True))["layout"]["xaxis"]
    assert "dtick" not in many and many["tickformat"] == "d"


def test_guard_refuses_foreign_hosts_origins_and_session_parameters():
    from multidict import CIMultiDict

    from storage.web import guard
    names = guard.host_names("127.0.0.1")

    def refused(method="GET", path="/index.html", query=(), **headers):
        h = CIMultiDict({k.replace("_", "-"): v for k, v in headers.items()})
        return guard.refusal(method, path, h, query, names)
    ws = {"Upgrade": "websocket", "Connection": "Upgrade"}
    assert refused(Host="127.0.0.1:8080") is None
    assert refused(Host="localhost:9999") is None                # an SSH tunnel's port
    assert refused(Host="[::1]:8080") is None
    assert refused(Host="attacker.example:8080")[0] == 403       # DNS rebinding
    assert refused()[0] == 400                                   # no Host
    assert refused(path="/ws", Host="127.0.0.1:8080", Origin="http://127.0.0.1:8080",
                   **ws) is None
    for origin in ("http://127.0.0.1:9000", "http://attacker.example", "null", None):
        extra = {} if origin is None else {"Origin": origin}
        assert refused(path="/ws", Host="127.0.0.1:8080", **extra, **ws)[0] == 403, origin
        assert refused("POST", "/paraview/", Host="127.0.0.1:8080", **extra)[0] == 403
    assert refused(Host="127.0.0.1:8080", Origin="http://127.0.0.1:9000")[0] == 403
    assert refused(path="/ws", Host="127.0.0.1:8080")[0] == 400      # no upgrade: no traceback
    assert refused(query=["sessionURL"], Host="127.0.0.1:8080")[0] == 400
    assert refused(query=["secret"], Host="127.0.0.1:8080")[0] == 400
    for page in ("/", "/index.html", "/INDEX.HTML"):             # the page takes none at all
        for q in (["wsChannel", "iframe"], ["wsProxy"], ["utm_source"]):
            assert refused(path=page, query=q, Host="127.0.0.1:8080")[0] == 400, (page, q)
    font = "/__trame_vuetify3/fonts/materialdesignicons-webfont.woff2"
    assert refused(path=font, query=["v"], Host="127.0.0.1:8080") is None     # ?v=7.4.47
    assert refused(path=font, query=["wsChannel"], Host="127.0.0.1:8080")[0] == 400
    wide = guard.host_names("0.0.0.0", ["proxy.example"])
    assert socket.gethostname().lower() in wide and "proxy.example" in wide
    assert "attacker.example" not in wide
    assert guard.is_loopback("::1") and guard.is_loopback("127.0.0.2")
    assert not guard.is_loopback("0.0.0.0") and not guard.is_loopback("myhost.example")


def test_guard_secret_is_random_and_rpcs_are_restricted():
    from storage.web import guard

    class FakeServer:
        def __init__(self):
            import argparse
            self.cli = argparse.ArgumentParser()
            self.cli.add_argument("--authKey", default="wslink-secret")
            self.cli.add_argument("--authKeyFile")
            self.controller = type("C", (), {"on_server_bind": type("B", (), {
                "add": staticmethod(lambda fn: None)})()})()
    a, b = FakeServer(), FakeServer()
    sa, sb = guard.install(a, "127.0.0.1"), guard.install(b, "127.0.0.1")
    assert a.cli.parse_args([]).authKey == sa != sb and len(sa) >= 40
    calls = []
    fmap = {uri: ("obj", lambda obj, *args, uri=uri: calls.append((uri, args)))
            for uri in ["trame.state.get", "trame.state.update", "trame.trigger",
                        "trame.lifecycle.update", "trame.error.client", "trame.force.push",
                        "application.exit", "application.exit.later", "viewport.image.push"]}
    guard.restrict_rpcs(fmap)
    assert "application.exit" not in fmap and "application.exit.later" not in fmap
    assert "viewport.image.push" not in fmap and "trame.force.push" not in fmap
    obj, update = fmap["trame.state.update"]
    assert update(obj, [{"key": "trame__template_main", "value": "<img onerror=x>"}]) == {
        "refused": ["trame__template_main"]}
    obj, life = fmap["trame.lifecycle.update"]
    assert life(obj, "server_ready") == {"refused": "server_ready"} and calls == []
    life(obj, "client_connected")
    assert calls == [("trame.lifecycle.update", ("client_connected",))]
