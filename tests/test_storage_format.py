"""The musclegait-run format: round trips, self-description, geometry, and clear errors."""
import functools
import pickle
import re
from collections import namedtuple
from pathlib import Path

import h5py
import numpy as np
import pytest

from gaits.errors import MusclegaitError
from gaits.schema import Biped, Body, Joint, Shape
from storage import synthetic
from storage.geometry import from_biped
from storage.reader import Run
from storage.schema import (CHANNELS, FIXED_DIMS, FORMAT, GROUPS, MODEL_DIMS, VERSION,
                            channels_of)
from simkit.channels import FAMILY_GROUPS
from storage.writer import RunWriter


def same_record(got, want):
    assert (got.id, got.generation, got.index) == (want.id, want.generation, want.index)
    np.testing.assert_array_equal(got.params, want.params)
    assert got.fitness == want.fitness and got.terms == want.terms
    assert got.failure == want.failure and got.duration == want.duration
    np.testing.assert_array_equal(got.failure_time, want.failure_time)


def test_channel_registry_matches_the_contract():
    """The shipped groups, in order; after them only groups a controller family registered (the
    tests' toy family's, once its module is imported)."""
    shipped = ["body_poses", "q_qd", "com", "feedback_torques", "controller", "contact",
               "excitations", "activations", "muscle_forces", "fibres", "metabolics", "reflex_terms"]
    assert list(GROUPS)[:len(shipped)] == shipped
    assert set(list(GROUPS)[len(shipped):]) <= set(FAMILY_GROUPS)
    shapes = {"body_pos": ("nb", "xyz"), "torque": ("nj", "xyz"), "stance": (),
              "foot_cop": ("foot", "xyz"), "activation": ("nm",), "q": ("nq",)}
    assert {c: CHANNELS[c].shape for c in shapes} == shapes
    for c in CHANNELS.values():
        assert set(c.shape) <= set(MODEL_DIMS) | set(FIXED_DIMS), c.name


@pytest.mark.parametrize("group", list(GROUPS))
def test_every_channel_group_round_trips(tmp_path, group):
    records = synthetic.write_run(tmp_path / "r.h5", groups=[group])
    run = Run(tmp_path / "r.h5")
    assert run.meta["channels"] == [c.name for c in channels_of([group])]
    for want in records:
        got = run.rollout(want.id)
        same_record(got, want)
        assert set(got.trajectory) == set(want.trajectory)
        for name, values in want.trajectory.items():
            dtype = CHANNELS[name].dtype if name in CHANNELS else "f8"
            assert got.trajectory[name].dtype == np.dtype(dtype)
            np.testing.assert_array_equal(got.trajectory[name], values.astype(dtype))


def test_the_readme_states_the_dtypes_a_run_file_holds(tmp_path):
    """README: "/trajectory/<channel> holds ... (float32, except `time`, float64, ..., and
    `stance`, int8; lzf+shuffle)" must be what the file holds, channel by channel."""
    text = " ".join((Path(__file__).parents[1] / "README.md").read_text().split())
    claim = re.search(r"holds every rollout's samples end to end \((\w+), except (.*?); "
                      r"lzf\+shuffle\)", text)
    assert claim, "the README's sentence on trajectory dtypes has changed"
    exceptions = dict(re.findall(r"`(\w+)`, (\w+)", claim[2]))
    assert set(exceptions) == {"time", "stance"}
    synthetic.write_run(tmp_path / "r.h5", generations=1)
    with h5py.File(tmp_path / "r.h5") as f:
        stored = {name: ds.dtype for name, ds in f["trajectory"].items()}
        assert f["trajectory/body_pos"].compression == "lzf" and f["trajectory/time"].shuffle
    assert set(stored) == {"time", *CHANNELS}
    for name, dtype in stored.items():
        assert dtype == np.dtype(exceptions.get(name, claim[1])), name


def test_file_describes_itself(tmp_path):
    synthetic.write_run(tmp_path / "r.h5", generations=3, per_generation=4)
    run = pickle.loads(pickle.dumps(Run(tmp_path / "r.h5")))      # picklable handle
    m = run.meta
    assert (m["format"], m["version"], m["seed"], m["rate_hz"]) == (FORMAT, VERSION, 7, 100.0)
    assert m["experiment_text"] == "[synthetic]\n" and m["param_names"] == ["kp", "kd"]
    assert m["term_names"] == ["effort", "tracking"] and m["groups"] == list(GROUPS)
    assert set(m["software"]) == {"musclegait", "numpy", "h5py", "hdf5", "python"}
    assert m["created"] and m["platform"] and m["meta"] == {"source": "storage.synthetic"}
    assert m["dims"] == {"nb": 4, "nj": 3, "nq": 14, "nv": 12, "nm": 3}
    assert (m["committed_generations"], m["n_rollouts"]) == (3, 12)
    gens = run.generations()
    assert gens["generation"].tolist() == [0, 1, 2] and gens["n_rollouts"].tolist() == [4, 4, 4]
    assert gens["n_failed"].tolist() == [1, 1, 1]
    table = run.rollouts()
    best = table[np.argmin(table["fitness"])]
    assert run.best().id == best["id"] == run.best_id()
    assert len(run.rollouts(generation=1)) == 4
    assert set(run.rollouts(failure="com_drop")["index"]) == {2}
    assert run.rollout(2).trajectory["time"].shape == (50,)     # failed half-way: shorter
    (arrays, attrs), first = run.checkpoint(), run.checkpoint(0)
    assert attrs == {"generation": 2} and arrays["x"].tolist() == [2.0, 2.0]
    assert first.attrs == {"generation": 0} and arrays["x"].dtype == np.float64


def test_geometry_of_a_hand_made_biped(tmp_path):
    ball = Shape("sphere", (0, 0, 0), radius=0.1)
    cap = Shape("capsule", (0, 0.1, 0), (0, -0.1, 0), 0.05)
    box = Shape("box", (-0.03, -0.02, -0.08), (0.03, 0.01, 0.06))
    biped = Biped("tiny", "pelvis", (0, 1, 0), bodies=(
        Body("pelvis", 10, (1, 1, 1), (ball,)), Body("lLeg", 3, (1, 1, 1), (cap,)),
        Body("rLeg", 3, (1, 1, 1), (cap,)), Body("lFoot", 1, (1, 1, 1), (box,))), joints=(
        Joint("lHip", "ball", "pelvis", "lLeg", (0.1, -0.1, 0), (0, 0.1, 0),
              ((1, 0, 0), (0, 1, 0))),
        Joint("rHip", "hinge", "pelvis", "rLeg", (-0.1, -0.1, 0), (0, 0.1, 0), ((1, 0, 0),)),
        Joint("lAnkle", "universal", "lLeg", "lFoot", (0, -0.1, 0), (0, 0.02, 0),
              ((1, 0, 0), (0, 0, 1)))))
    Muscle = namedtuple("Muscle", "name via")
    muscles = [Muscle("glu", [("pelvis", (0, 0, -0.1)), ("lLeg", (0, 0.05, -0.05))]),
               Muscle("gas", [("lLeg", (0, 0.1, -0.05)), ("lLeg", (0, -0.1, -0.05)),
                              ("lFoot", (0, 0, -0.08))])]
    g = from_biped(biped, muscles)
    assert g["body_parent"].tolist() == [-1, 0, 0, 1]
    assert (g["nq"], g["nv"]) == (7 + 4 + 1 + 2, 6 + 3 + 1 + 2)
    assert g["joint_child"].tolist() == [1, 2, 3]
    assert g["shape_kind"] == ["sphere", "capsule", "capsule", "box"]
    assert g["muscle_via_start"].tolist() == [0, 2] and g["via_body"].tolist() == [0, 1, 1, 1, 3]
    reordered = from_biped(biped, body_names=["pelvis", "rLeg", "lLeg", "lFoot"])
    assert reordered["joint_child"].tolist() == [2, 1, 3]
    synthetic.write_run(tmp_path / "r.h5", geometry=g, generations=1)
    back = Run(tmp_path / "r.h5").geometry()
    assert back.keys() == g.keys()
    for k, v in g.items():
        assert np.array_equal(back[k], v) if isinstance(v, np.ndarray) else back[k] == v, k
    with pytest.raises(MusclegaitError, match="no body 'hand'"):
        from_biped(biped, [Muscle("x", [("hand", (0, 0, 0))])])


def test_append_after_a_clean_close(tmp_path):
    p = tmp_path / "r.h5"
    synthetic.write_run(p, generations=2)
    geometry = synthetic.fake_geometry()
    with RunWriter.open_append(p) as w:
        assert (w.generations, w.last_generation) == (2, 1)
        w.write_generation(5, synthetic.records(5, 2, geometry, list(GROUPS), 100.0, n_params=2,
                                                term_names=["effort", "tracking"], first_id=100))
    run = Run(p)
    assert run.generations()["generation"].tolist() == [0, 1, 5]
    assert run.rollout(101).trajectory["body_pos"].shape == (100, 4, 3)
    with pytest.raises(MusclegaitError, match="generation 5 has no checkpoint"):
        run.checkpoint()


def as_format_1(path, checkpoints) -> None:
    """Make a run file one of format 1, as musclegait wrote before checkpoints were data: its
    generations' checkpoints are the bytes `checkpoints` (pickles, then) in a `checkpoint`
    column of variable-length bytes."""
    with h5py.File(path, "a") as f:
        f.attrs["version"] = 1
        g = f["generations"]
        for name in ("state", "state_float", "state_int"):
            del g[name]
        column = g.create_dataset("checkpoint", shape=(len(checkpoints),), maxshape=(None,),
                                  chunks=(256,), dtype=h5py.vlen_dtype(np.uint8))
        for i, data in enumerate(checkpoints):
            column[i] = np.frombuffer(data, np.uint8)


def test_rollouts_re_run_after_a_lost_worker_are_counted_per_generation(tmp_path):
    p = tmp_path / "r.h5"
    synthetic.write_run(p, generations=1)
    geometry = synthetic.fake_geometry()
    more = functools.partial(synthetic.records, n=2, geometry=geometry, groups=[], rate_hz=100.0,
                             n_params=2, term_names=["effort", "tracking"])
    with RunWriter.open_append(p) as w:
        w.write_generation(1, more(1, first_id=50), rerun_rollouts=2)
    assert Run(p).generations()["rerun_rollouts"].tolist() == [0, 2]
    as_format_1(p, [b"old"] * 2)
    with h5py.File(p, "a") as f:                       # as format 1 wrote it before the column
        del f["generations/rerun_rollouts"]
    assert Run(p).generations()["rerun_rollouts"].tolist() == [0, 0]
    assert Run(p).generations()["checkpoint_bytes"].tolist() == [3, 3]
    with pytest.raises(MusclegaitError, match="format 1, whose optimizer checkpoints are pickles"):
        RunWriter.open_append(p)                       # never appended to (nor resumed)


def test_writer_rejects_bad_records_before_writing(tmp_path):
    p = tmp_path / "r.h5"
    synthetic.write_run(p, generations=1)
    geometry = synthetic.fake_geometry()

    def recs(**change):
        r = synthetic.records(1, 2, geometry, list(GROUPS), 100.0, n_params=2,
                              term_names=["effort", "tracking"], first_id=10)
        for k, v in change.items():
            setattr(r[1], k, v)
        return r

    bad_traj = recs()[1].trajectory
    bad_traj["torque"] = bad_traj["torque"][:, :2]
    with RunWriter.open_append(p) as w:
        cases = [(0, recs(), "generations must increase"),
                 (1, recs(id=0), "rollout id 0 logged twice"),
                 (1, recs(params=np.zeros(3)), "params have shape"),
                 (1, recs(terms={"effort": 1.0}), "terms"),
                 (1, recs(trajectory=bad_traj), "channel torque has shape"),
                 (1, recs(generation=4), "generation 4 in generation 1")]
        for gen, records, message in cases:
            with pytest.raises(MusclegaitError, match=message):
                w.write_generation(gen, records)
    assert Run(p).meta["n_rollouts"] == 3


def test_create_refuses_bad_setups(tmp_path):
    p = tmp_path / "r.h5"
    synthetic.write_run(p, generations=1)
    kw = dict(experiment_text="", seed=0, geometry=synthetic.fake_geometry(),
              param_names=["a"], term_names=["t"], groups=["com"], rate_hz=100.0)
    with pytest.raises(MusclegaitError, match="already exists"):
        RunWriter.create(p, **kw)
    bad = [({"groups": ["nope"]}, "unknown channel group 'nope'"),
           ({"groups": ["activations"], "geometry": synthetic.fake_geometry(n_muscles=0)},
            "need muscles"),
           ({"param_names": ["a", "a"]}, "duplicate parameter name 'a'"),
           ({"rate_hz": 0}, "rate must be positive"),
           ({"meta": {"x": object()}}, "not JSON-serializable")]
    for change, message in bad:
        with pytest.raises(MusclegaitError, match=message):
            RunWriter.create(tmp_path / "new.h5", **{**kw, **change})
        assert not (tmp_path / "new.h5").exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.h5"]     # no temporary left


def test_bad_files_give_one_clear_line(tmp_path):
    good = tmp_path / "good.h5"
    synthetic.write_run(good, generations=1, groups=["com"])
    (tmp_path / "text.h5").write_text("hello\n")
    (tmp_path / "cut.h5").write_bytes(good.read_bytes()[:3000])
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["x"] = np.arange(3)
    newer = tmp_path / "newer.h5"
    newer.write_bytes(good.read_bytes())
    with h5py.File(newer, "a") as f:
        f.attrs["version"] = VERSION + 1
    cases = {"missing.h5": "no such run file", "text.h5": "not an HDF5 file",
             "cut.h5": "damaged or truncated", "foreign.h5": "not a musclegait run file",
             "newer.h5": f"format version {VERSION + 1}, newer"}
    for name, message in cases.items():
        with pytest.raises(MusclegaitError, match=message) as info:
            Run(tmp_path / name)
        assert "\n" not in str(info.value)
    run = Run(good)
    with pytest.raises(MusclegaitError, match="no rollout with id 99"):
        run.rollout(99)
    with pytest.raises(MusclegaitError, match="'activation' is not logged in this run"):
        run.rollout(0, ["activation"])
    with pytest.raises(MusclegaitError, match="'bogus' is an unknown channel"):
        run.rollout(0, ["bogus"])
    with pytest.raises(MusclegaitError, match="newer"):
        RunWriter.open_append(newer)


def test_a_failed_background_write_is_raised_and_loses_nothing_committed(tmp_path, monkeypatch):
    import storage.writer as writer
    p = tmp_path / "r.h5"
    synthetic.write_run(p, generations=2)
    geometry = synthetic.fake_geometry()
    w = RunWriter.open_append(p)
    assert w.background

    def disk_full(group, at, columns):
        raise OSError("No space left on device")

    monkeypatch.setattr(writer, "_append", disk_full)
    w.write_generation(2, synthetic.records(2, 2, geometry, list(GROUPS), 100.0, n_params=2,
                                            term_names=["effort", "tracking"], first_id=50))
    with pytest.raises(writer.DiskFull, match=f"no space left on {tmp_path} writing generation 2: "
                                              f"{p} has 2 generations committed; free space and "
                                              f"`musclegait resume {p}`"):
        w.wait()
    with pytest.raises(MusclegaitError, match="closed"):
        w.write_generation(3, [])
    assert Run(p).meta["committed_generations"] == 2


def test_sizes_measure_every_group():
    from optimize.bench.sizes import CODECS, measure
    g = synthetic.fake_geometry()
    trajs = [synthetic.trajectory(g, list(GROUPS), 2.0, 100.0, seed=i) for i in range(2)]
    rows = measure(trajs, 100.0)
    assert [r["group"] for r in rows] == ["time", *GROUPS]
    for r in rows:
        assert all(r[c] > 0 and r[c + " us"] > 0 for c in CODECS)
    assert rows[0]["raw"] == 800                  # time: 8 bytes x 100 samples per second


def test_every_truncation_of_a_run_file_is_one_clear_line(tmp_path):
    """Down to the HDF5 signature and the superblock version/flags bytes (8-11) read to tell a
    file being written: cut anywhere, a run file is refused in one line, never a traceback."""
    good = tmp_path / "good.h5"
    synthetic.write_run(good, generations=1, groups=["com"])
    data = good.read_bytes()
    for size in [*range(0, 64), 100, 1000, len(data) // 2, len(data) - 1]:
        cut = tmp_path / f"cut{size}.h5"
        cut.write_bytes(data[:size])
        with pytest.raises(MusclegaitError, match="not an HDF5 file|damaged or truncated") as info:
            Run(cut)
        assert "\n" not in str(info.value), size


@pytest.mark.parametrize("command", ["browse", "resume", "replay", "show"])
def test_commands_refuse_a_ten_byte_run_file_in_one_line(tmp_path, capsys, command):
    from optimize.cli import main
    good, cut = tmp_path / "good.h5", tmp_path / "t.h5"
    synthetic.write_run(good, generations=1, groups=["com"])
    cut.write_bytes(good.read_bytes()[:10])
    assert main([command, str(cut)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"musclegait {command}: error: {cut}: ") and err.count("\n") == 1
