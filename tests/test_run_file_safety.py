"""A run file is data, never code: no package loads anything of a file as code, a file whose
checkpoint was replaced by a pickle that would run a command runs nothing, and a damaged or
edited file (a truncated or missing dataset, a wrong dtype, attributes that are not what the
schema says) ends every command that opens run files in one line naming the file and what is
wrong, exit 2, with nothing written. Files of format 1 (checkpoints pickled, as musclegait
wrote them before format 2) still browse, show, plot, replay, export and evaluate, and are
refused by `resume` in one line."""
import os
import pickle
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from gaits.errors import MusclegaitError
from optimize.cli import main
from optimize.experiment import parse_experiment
from optimize.run import optimize
from storage.reader import Run
from test_faults import TRAJ_EXPERIMENT, traj_rollouts
from test_storage_format import as_format_1

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gaits", "simkit", "storage", "optimize")
# What would turn bytes of a file into running code: unpickling, marshal, eval/exec, a YAML
# or NumPy load that builds objects; `loads(` other than json's and tomllib's.
CODE_FROM_DATA = re.compile(r"pickle\.loads?\b|Unpickler|\bmarshal\b|\bshelve\b|\beval\(|\bexec\("
                            r"|(?<!json\.)(?<!tomllib\.)\bloads\(|allow_pickle\s*=\s*True"
                            r"|yaml\.(?:unsafe_)?load\(")


def test_no_package_turns_data_into_code():
    hits = [f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
            for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))
            for n, line in enumerate(path.read_text().splitlines(), 1)
            if CODE_FROM_DATA.search(line)]
    assert hits == []


@pytest.mark.parametrize("line, found", [
    ("driver = pickle.loads(data)", True), ("x = pickle.load(fh)", True),
    ("eval(text)", True), ("exec(code, {})", True), ("marshal.loads(b)", True),
    ("np.load(p, allow_pickle=True)", True), ("state = loads(data)", True),
    ("meta = json.loads(text)", False), ("data = tomllib.loads(text)", False),
    ("ast.literal_eval(s)", False), ("pickle.dumps(x)", False)])
def test_the_search_finds_what_it_looks_for(line, found):
    assert bool(CODE_FROM_DATA.search(line)) == found


# --- files -----------------------------------------------------------------------------------

class RunsACommand:
    """Unpickled, it runs `touch MARKER`: what a hostile checkpoint would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_the_hostile_pickle_does_run_its_command(tmp_path):
    """The control: what the tests below put into files runs a command when unpickled."""
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(RunsACommand(marker)))
    assert marker.exists()


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """Two committed generations of the cheap experiment, with (synthetic) body poses."""
    path = tmp_path_factory.mktemp("safety") / "base.h5"
    exp = parse_experiment(TRAJ_EXPERIMENT.replace("generations = 40", "generations = 2"),
                           "traj.toml")
    optimize(exp, path, fn=traj_rollouts)
    return path


def _replace(f, name, data, dtype=None):
    """Dataset `name` made anew holding `data`."""
    del f[name]
    f.create_dataset(name, data=data, dtype=dtype, maxshape=(None, *np.shape(data)[1:]))


def pickle_for_the_state(f, hostile):
    """The checkpoints replaced by the hostile pickle, where format 2 keeps the state."""
    rows = len(f["generations/state"])
    column = np.empty(rows, dtype=object)
    column[:] = [np.frombuffer(hostile, np.uint8)] * rows
    _replace(f, "generations/state", column, h5py.vlen_dtype(np.uint8))


def pickle_as_text(f, hostile):
    f["generations/state"][1] = hostile.decode("latin-1")


def truncated(name, rows):
    def tamper(f, hostile):
        f[name].resize(rows, axis=0)
    return tamper


def retyped(name, dtype):
    def tamper(f, hostile):
        _replace(f, name, f[name][()].astype(dtype))
    return tamper


def missing(name):
    def tamper(f, hostile):
        del f[name]
    return tamper


def attribute(name, value):
    def tamper(f, hostile):
        f.attrs[name] = value
    return tamper


BAD_FILES = {
    "pickle-for-the-state": (pickle_for_the_state,
                             "generations/state holds variable-length uint8, not strings"),
    "truncated-fitness": (truncated("rollouts/fitness", 5), "rollouts/fitness has 5 rows, 12 committed"),
    "truncated-trajectory": (truncated("trajectory/body_pos", 100),
                             "trajectory/body_pos has 100 rows"),
    "missing-fitness": (missing("rollouts/fitness"), "rollouts/fitness missing"),
    "fitness-int32": (retyped("rollouts/fitness", np.int32), "rollouts/fitness holds int32, not float64"),
    "poses-float64": (retyped("trajectory/body_quat", np.float64),
                      "trajectory/body_quat holds float64, not float32"),
    "dims-text": (attribute("dims", '{"nb": "fifteen", "nj": 1, "nq": 1, "nv": 1, "nm": 0}'),
                  "attribute 'dims' is not a count of each of nb, nj, nq, nv, nm"),
    "dims-not-the-geometry": (attribute("dims", '{"nb": 3, "nj": 2, "nq": 9, "nv": 8, "nm": 0}'),
                              "trajectory/body_pos has shape"),
    "a-parameter-more": (attribute("param_names", '["a", "b", "c", "d", "e", "f", "g", "h", "i", "j", "k"]'),
                         "rollouts/params has shape (12, 10), not (rows, 11)"),
    "unknown-group": (attribute("groups", '["body_poses", "xray"]'), "unknown channel group 'xray'"),
    "channels-not-the-groups": (attribute("channels", '["time"]'),
                                "attribute 'channels' is not the channels of its groups"),
    "rate-text": (attribute("rate_hz", "fast"), "attribute seed or rate_hz"),
}
COMMANDS = {
    "browse": ["browse", "{p}"], "show": ["show", "{p}", "--rollout", "best"],
    "plot": ["plot", "{p}", "joints", "--out", "{tmp}/x.png"],
    "replay": ["replay", "{p}", "--out", "{tmp}/x.png"],
    "export": ["export", "{p}", "--rollout", "best", "--out", "{tmp}/x.csv"],
    "evaluate": ["evaluate", "{p}", "--rollout", "best", "--scenarios", "{tmp}/held.toml",
                 "--backend", "serial", "--engine", "numpy"],
    "resume": ["resume", "{p}", "--quiet"],
    "serve": ["serve", "{p}", "--port", "0"],
}
HELD_OUT = '[[scenarios]]\nname = "nominal"\n'


def command(name, path, tmp):
    (tmp / "held.toml").write_text(HELD_OUT)
    return [a.format(p=path, tmp=tmp) for a in COMMANDS[name]]


@pytest.mark.parametrize("name", COMMANDS)
@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_run_file_is_one_line_for_every_command(tmp_path, capsys, base, case, name):
    tamper, problem = BAD_FILES[case]
    path, marker = tmp_path / f"{case}.h5", tmp_path / "ran"
    shutil.copy(base, path)
    with h5py.File(path, "a") as f:
        tamper(f, pickle.dumps(RunsACommand(marker)))
    before = path.read_bytes()
    assert main(command(name, path, tmp_path)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"musclegait {name}: error: {path}: "), err
    assert problem in err, err
    assert not marker.exists() and path.read_bytes() == before
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.csv").exists()


def test_resume_of_a_file_missing_a_column_writes_nothing(tmp_path, capsys, base):
    """It once ran a generation, appended 4 rows to rollouts/id and failed with a traceback."""
    path = tmp_path / "no-fitness.h5"
    shutil.copy(base, path)
    with h5py.File(path, "a") as f:
        del f["rollouts/fitness"]
        rows = len(f["rollouts/id"])
    assert main(["resume", str(path), "--generations", "1", "--quiet"]) == 2
    assert capsys.readouterr().err == (f"musclegait resume: error: {path}: damaged run file "
                                       "(rollouts/fitness missing)\n")
    with h5py.File(path, "r") as f:
        assert len(f["rollouts/id"]) == rows and f["committed_generations"][()] == 2


def test_a_checkpoint_replaced_by_a_pickle_as_text_is_one_line_on_resume(tmp_path, capsys, base):
    """The pickle's bytes as the state's text: the layout is whole, so the rollouts still read;
    resume reads the state as JSON and says it is not."""
    path, marker = tmp_path / "text.h5", tmp_path / "ran"
    shutil.copy(base, path)
    with h5py.File(path, "a") as f:
        pickle_as_text(f, pickle.dumps(RunsACommand(marker), protocol=0))
    assert main(["resume", str(path), "--quiet"]) == 2
    assert capsys.readouterr().err == (f"musclegait resume: error: {path}: damaged run file (the "
                                       "checkpoint of generation 1: its state is not valid JSON)\n")
    assert main(["browse", str(path)]) == 0 and not marker.exists()


def test_a_format_1_file_with_a_hostile_pickle_reads_and_is_never_resumed(tmp_path, capsys, base):
    """As musclegait wrote run files before format 2, with checkpoints that run a command when
    unpickled: every reading command works and runs nothing; resume refuses in one line."""
    pytest.importorskip("trame", reason="the web extra (trame) is not installed")
    from storage.web import views
    path, marker = tmp_path / "old.h5", tmp_path / "ran"
    shutil.copy(base, path)
    as_format_1(path, [pickle.dumps(RunsACommand(marker))] * 2)
    assert Run(path).meta["version"] == 1
    for name in ("browse", "show", "plot", "replay", "export", "evaluate"):
        assert main(command(name, path, tmp_path)) == 0, name
    assert (tmp_path / "x.png").stat().st_size > 0 and (tmp_path / "x.csv").stat().st_size > 0
    run = Run(path)                                   # what serve's page loads
    assert views.card(run) and len(views.rows([run])) == 12
    capsys.readouterr()
    before = path.read_bytes()
    assert main(["resume", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == (f"musclegait resume: error: {path}: written in run-file format 1, whose "
                   "optimizer checkpoints are pickles (which can run any code when loaded): it "
                   "cannot be resumed or appended to; browse, show, plot, replay and export "
                   "read it, and `musclegait optimize` runs its experiment again\n")
    assert path.read_bytes() == before
    with pytest.raises(MusclegaitError, match="format 1, whose optimizer checkpoints are pickles"):
        Run(path).checkpoint(-1)                      # the reader never hands the bytes out
    assert not marker.exists()
