"""Faults from outside: two runs racing for one `--out`, a full disk, an `--out` that cannot be
written, tampered run files, names that would write outside runs/, a converter told to overwrite
its own source, Ray's output on a `--json` run. Each ends in one line (exit 2) with the committed
generations intact; the cheap stand-in rollouts of test_optimize_run keep it fast."""
import json
import os
import re
import shutil
import subprocess
import sys
import zlib

import h5py
import numpy as np
import pytest

from optimize.cli import main
from optimize.experiment import parse_experiment
from optimize.run import optimize
from storage.reader import Run
from test_optimize_run import EXPERIMENT, cheap_rollouts, experiment, rollouts, same

TESTS = os.path.dirname(os.path.abspath(__file__))
# The cheap experiment with a trajectory per rollout (synthetic body poses, ~0.2 MB a generation).
TRAJ_EXPERIMENT = EXPERIMENT.replace(
    'stop = { generations = 4 }', 'stop = { generations = 40 }').replace(
    '[logging]\nsubset = "none"',
    '[logging]\nsubset = "all"\ngroups = ["body_poses"]\nrate_hz = 200.0')
_GEOMETRY: dict = {}


def traj_rollouts(spec, X):
    """cheap_rollouts, each with a synthetic trajectory of the run's groups (seeded by its
    parameters: the same rows give the same trajectories in every process)."""
    from gaits.library import load_gait
    from storage import synthetic
    from storage.geometry import from_biped
    if spec.gait not in _GEOMETRY:
        _GEOMETRY[spec.gait] = from_biped(load_gait(spec.gait).biped)
    groups, rate = spec.record
    out = cheap_rollouts(spec, X)
    for x, o in zip(X, out):
        o.trajectory = synthetic.trajectory(_GEOMETRY[spec.gait], groups, spec.duration, rate,
                                            seed=zlib.crc32(np.asarray(x).tobytes()))
    return out


# `musclegait` in a child process, its rollouts by a function of this module; `before` runs first.
CLI = """
import functools, sys
sys.path.insert(0, {tests!r})
import optimize.run as R
import test_faults
import test_optimize_run
fn = {fn}
optimize, resume = R.optimize, R.resume
R.optimize = lambda experiment, out=None, **kw: optimize(experiment, out, **{{**kw, "fn": fn}})
R.resume = lambda path, generations=None, **kw: resume(path, generations, **{{**kw, "fn": fn}})
{before}
from optimize.cli import main
sys.exit(main(sys.argv[1:]))
"""


def cli(args, fn="test_faults.traj_rollouts", before="", **kwargs):
    script = CLI.format(tests=TESTS, fn=fn, before=before)
    return subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True,
                          text=True, **kwargs)


def one_error(stderr: str, command: str = "optimize") -> str:
    """The one error line of a command's stderr (progress lines aside)."""
    for noise in ("Traceback", "HDF5", "Exception ignored", "h5py"):
        assert noise not in stderr
    errors = [line for line in stderr.splitlines() if not line.startswith("gen ")]
    assert len(errors) == 1 and errors[0].startswith(f"musclegait {command}: error: "), stderr
    return errors[0]


# --- two runs, one --out ---------------------------------------------------------------------

def test_a_run_whose_out_is_created_meanwhile_is_refused_not_written_over(tmp_path, monkeypatch):
    """The name is taken between the existence check and the publication of the new file (by
    a run started from RunWriter.create's check of the geometry, its second: `prepare` has the
    first)."""
    from storage import geometry, writer
    out = tmp_path / "same.h5"
    check, calls = geometry.check, []

    def meanwhile(g):
        calls.append(1)
        if len(calls) == 2:
            optimize(experiment("seed=12", "driver.stop.generations=1"), out, fn=cheap_rollouts)
        return check(g)
    monkeypatch.setattr(geometry, "check", meanwhile)
    with pytest.raises(writer.MusclegaitError, match="already exists with 1 committed generation"):
        optimize(experiment("seed=11", "driver.stop.generations=1"), out, fn=cheap_rollouts)
    assert Run(out).meta["seed"] == 12 and len(Run(out).rollouts()) == 6
    assert os.listdir(tmp_path) == ["same.h5"]


def test_an_out_another_run_is_writing_is_refused_without_advising_resume(tmp_path):
    from storage.synthetic import fake_geometry
    from storage.writer import RunWriter
    out = tmp_path / "busy.h5"
    with RunWriter.create(out, experiment_text="", seed=1, geometry=fake_geometry(),
                          param_names=["a"], term_names=["t"], groups=[], rate_hz=100.0):
        with pytest.raises(Exception) as caught:
            optimize(experiment(), out, fn=cheap_rollouts)
    message = str(caught.value)
    assert "another process is writing it" in message and "musclegait resume" not in message


def test_two_runs_racing_for_one_out_one_wins_the_other_refuses(tmp_path):
    """Started together (slow rollouts: they overlap); 3 tries, each: one exit 0 and one exit 2,
    and the file holds the winner's seed's rollouts, as a run of it alone."""
    experiment_file = tmp_path / "cheap.toml"
    experiment_file.write_text(EXPERIMENT)
    for seed in (11, 12):
        optimize(experiment(f"seed={seed}"), tmp_path / f"alone{seed}.h5", fn=cheap_rollouts)
    for attempt in range(3):
        out = tmp_path / f"same{attempt}.h5"
        script = CLI.format(tests=TESTS, fn="test_optimize_run.slow_cheap_rollouts", before="")
        procs = {seed: subprocess.Popen([sys.executable, "-c", script, "optimize",
                                         str(experiment_file), "--seed", str(seed), "--out",
                                         str(out), "--quiet"], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True) for seed in (11, 12)}
        results = {seed: (p.wait(timeout=120), p.stderr.read()) for seed, p in procs.items()}
        codes = sorted(code for code, _ in results.values())
        assert codes == [0, 2], results
        (loser_err,) = [err for code, err in results.values() if code == 2]
        line = one_error(loser_err)         # the winner still writing it, else done with it
        assert ("already exists, and another process is writing it" in line
                and "musclegait resume" not in line) or "with 4 committed generations" in line, line
        winner = Run(out).meta["seed"]
        assert results[winner][0] == 0
        assert same(rollouts(out), rollouts(tmp_path / f"alone{winner}.h5"))
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


# --- a full disk ----------------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """A 3 MB tmpfs (needs root; skipped without)."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a small tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)],
                          capture_output=True)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.decode().strip()}")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def remount(disk, size: str) -> None:
    subprocess.run(["mount", "-o", f"remount,size={size}", str(disk)], check=True)


@pytest.mark.parametrize("race", [False, True], ids=["filled-by-the-run", "filled-meanwhile"])
def test_a_full_disk_stops_the_run_in_one_line_and_resume_after_freeing_space_is_identical(
        tmp_path, small_disk, race):
    """filled-meanwhile: the check of the free space before a generation is switched off, as
    when something else fills the disk between it and the write, so HDF5's write itself fails."""
    experiment_file = tmp_path / "traj.toml"
    experiment_file.write_text(TRAJ_EXPERIMENT)
    out = small_disk / "run.h5"
    before = "import storage.writer as W; W._check_space = lambda *a: None" if race else ""
    done = cli(["optimize", experiment_file, "--out", out], before=before, timeout=300)
    assert done.returncode == 2, done.stderr[-3000:]
    line = one_error(done.stderr)
    m = re.fullmatch(rf"musclegait optimize: error: no space left on {small_disk}.*: {out} has "
                     rf"(\d+) generations committed; free space and `musclegait resume {out}`",
                     line)
    assert m, line
    n = int(m[1])
    assert 2 <= n < 40 and Run(out).meta["committed_generations"] == n
    assert sum(line.startswith("gen ") for line in done.stderr.splitlines()) == n
    still = cli(["resume", out, "--quiet"], timeout=300)          # still full: refused, intact
    assert still.returncode == 2 and f"has {n} generations committed" in one_error(still.stderr,
                                                                                  "resume")
    assert Run(out).meta["committed_generations"] == n
    remount(small_disk, "64m")
    done = cli(["resume", out, "--quiet"], timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    straight = tmp_path / "straight.h5"
    optimize(parse_experiment(TRAJ_EXPERIMENT, "traj.toml"), straight, fn=traj_rollouts)
    a, b = rollouts(straight), rollouts(out)
    assert same(a, b) and a[1].tobytes() == b[1].tobytes()
    last = int(Run(straight).rollouts()["id"][-1])
    np.testing.assert_array_equal(Run(out).rollout(last).trajectory["body_pos"],
                                  Run(straight).rollout(last).trajectory["body_pos"])
    assert os.listdir(small_disk) == ["run.h5"]


def test_a_disk_full_at_creation_is_one_line_and_leaves_nothing(tmp_path, small_disk):
    filler = small_disk / "filler"
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    filler.write_bytes(bytes(free - 100_000))
    experiment_file = tmp_path / "traj.toml"
    experiment_file.write_text(TRAJ_EXPERIMENT)
    done = cli(["optimize", experiment_file, "--out", small_disk / "run.h5"], timeout=300)
    assert done.returncode == 2
    assert re.fullmatch(rf"musclegait optimize: error: no space left on {small_disk} .* for a new "
                        "run file: free space and run it again", one_error(done.stderr))
    assert os.listdir(small_disk) == ["filler"]


# --- an --out that cannot be written --------------------------------------------------------

@pytest.fixture
def read_only_dir(tmp_path):
    """A folder no one may write to: a read-only tmpfs for root (whom permissions do not stop),
    else a folder without write permission."""
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() == 0:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(d)],
                              capture_output=True)
        if done.returncode:
            pytest.skip("cannot mount a read-only tmpfs")
        yield d
        subprocess.run(["umount", "-l", str(d)], capture_output=True)
    else:
        d.chmod(0o555)
        yield d
        d.chmod(0o755)


@pytest.mark.parametrize("where", ["read-only", "proc", "proc-subfolder"])
@pytest.mark.parametrize("command", ["optimize", "simulate"])
def test_an_out_that_cannot_be_written_is_one_line(tmp_path, capsys, monkeypatch, read_only_dir,
                                                   where, command):
    out = {"read-only": read_only_dir / "run.h5", "proc": "/proc/run.h5",
           "proc-subfolder": "/proc/musclegait/run.h5"}[where]
    experiment_file = tmp_path / "cheap.toml"
    experiment_file.write_text(EXPERIMENT)
    args = (["optimize", str(experiment_file), "--quiet"] if command == "optimize"
            else ["simulate", "fWalk", "--duration", "0.05"])
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(os.path.dirname(out)) in err, err
    assert "cannot create" in err or "no such directory" in err, err
    assert not os.path.exists(out)


def test_duplicate_logging_groups_are_one_line(tmp_path, capsys):
    experiment_file = tmp_path / "cheap.toml"
    experiment_file.write_text(EXPERIMENT)
    out = tmp_path / "run.h5"
    assert main(["optimize", str(experiment_file), "--set", 'logging.subset="all"', "--set",
                 'logging.groups=["com","com"]', "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "duplicate channel group name 'com'" in err
    assert not out.exists()


# --- tampered run files ---------------------------------------------------------------------

def _attribute(name, value):
    def tamper(f):
        f.attrs[name] = value
    return tamper


def _committed(value):
    def tamper(f):
        del f["committed_generations"]
        f["committed_generations"] = value
    return tamper


def _checkpoint(f):
    """An edited checkpoint that is still a JSON checkpoint: a counter made text."""
    state = json.loads(f["generations/state"][1])
    state["attrs"]["fields"]["es.countiter"] = "five"
    f["generations/state"][1] = json.dumps(state)


TAMPERED = {
    "version-text": (_attribute("version", "two"), "format version 'two', not a whole number"),
    "version-array": (_attribute("version", np.array([1, 1])), "format version [1, 1]"),
    "version-1.5": (_attribute("version", 1.5), "format version 1.5, not a whole number"),
    "committed-99": (_committed(np.int64(99)), "committed_generations is 99, but it holds 2"),
    "committed-minus-1": (_committed(np.int64(-1)), "committed_generations is -1"),
    "bad-json": (_attribute("param_names", "{not json"), "attribute 'param_names' is not valid"),
    "json-not-names": (_attribute("groups", "3"), "attribute 'groups' is not a list of names"),
}
COMMANDS = {
    "browse": ["browse", "{p}"], "show": ["show", "{p}"],
    "plot": ["plot", "{p}", "joints", "--out", "{tmp}/x.png"],
    "export": ["export", "{p}", "--out", "{tmp}/x.csv"],
    "resume": ["resume", "{p}", "--generations", "1", "--quiet"],
}


@pytest.fixture(scope="module")
def two_generations(tmp_path_factory):
    path = tmp_path_factory.mktemp("tampered") / "base.h5"
    optimize(experiment("driver.stop.generations=2"), path, fn=cheap_rollouts)
    return path


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", TAMPERED)
def test_a_tampered_run_file_is_one_line_for_every_command(tmp_path, capsys, two_generations,
                                                           case, command):
    tamper, message = TAMPERED[case]
    path = tmp_path / f"{case}.h5"
    shutil.copy(two_generations, path)
    with h5py.File(path, "a") as f:
        tamper(f)
    assert main([a.format(p=path, tmp=tmp_path) for a in COMMANDS[command]]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_a_corrupt_checkpoint_is_one_line_on_resume_and_the_rest_still_reads(tmp_path, capsys,
                                                                           two_generations):
    path = tmp_path / "checkpoint.h5"
    shutil.copy(two_generations, path)
    with h5py.File(path, "a") as f:
        _checkpoint(f)
    before = path.read_bytes()
    assert main(["resume", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("the checkpoint of its last committed generation (of 2) "
                                     "cannot be resumed (field es.countiter: str") in err
    assert path.read_bytes() == before
    for args in (["browse", str(path)], ["show", str(path)]):
        assert main(args) == 0
    capsys.readouterr()


# --- experiment names, import-simbicon's output ---------------------------------------------

@pytest.mark.parametrize("name", ["../../x", "", "a/b", ".hidden", " padded"])
def test_a_name_that_is_no_plain_file_name_is_refused(tmp_path, capsys, monkeypatch, name):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    (work / "cheap.toml").write_text(EXPERIMENT)
    assert main(["optimize", "cheap.toml", "--set", f"name={json.dumps(name)}", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "name: must be a plain file name" in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "cheap.toml"]


def test_import_simbicon_refuses_to_overwrite_its_own_source(tmp_path, capsys):
    from test_gaits_cli import RBS
    source = tmp_path / "arm.rbs"
    source.write_text(RBS)
    os.symlink(source, tmp_path / "link.rbs")
    for out in (source, tmp_path / "link.rbs", tmp_path / "sub" / ".." / "arm.rbs"):
        assert main(["import-simbicon", str(source), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is the SimBiCon file being converted" in err
        assert source.read_text() == RBS


# --- Ray: stdout is the command's -----------------------------------------------------------

def test_a_lost_ray_worker_leaves_json_output_clean(tmp_path):
    pytest.importorskip("ray")
    experiment_file = tmp_path / "cheap.toml"
    experiment_file.write_text(EXPERIMENT)
    marker = tmp_path / "killed"
    fn = (f"functools.partial(__import__('test_optimize_run').kill_first_call, {str(marker)!r}); "
          "from ray import cloudpickle; "
          "cloudpickle.register_pickle_by_value(__import__('test_optimize_run'))")
    done = cli(["optimize", experiment_file, "--backend", "ray", "--workers", "2", "--out",
                tmp_path / "ray.h5", "--json"], fn=fn, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert marker.exists()                              # a worker did die
    summary = json.loads(done.stdout)                   # nothing of Ray's on stdout
    assert summary["generations"] == 4 and summary["rerun_rollouts"] > 0
