"""Joint angles for OpenSim come from body poses when the controller group is not logged."""
import numpy as np

from optimize.cli import main
from storage import export
from storage.reader import Run


def test_joint_orientations_from_body_poses_equal_the_logged_ones(tmp_path):
    path = tmp_path / "fwalk.h5"
    assert main(["simulate", "fWalk", "--duration", "0.3", "--out", str(path)]) == 0
    run = Run(path)
    tr = run.rollout(0).trajectory
    derived = export.joint_quaternions(tr["body_quat"].astype(float), run.geometry())
    logged = tr["joint_quat"].astype(float)
    sign = np.sign((derived * logged).sum(-1, keepdims=True))      # q and -q are one rotation
    assert np.abs(derived * sign - logged).max() < 1e-5                # float32 storage


def test_mot_export_without_the_controller_group(tmp_path, capsys):
    out = tmp_path / "run.h5"
    assert main(["optimize", "--quiet", "--out", str(out), "--backend", "serial",
                 "--set", "duration=0.2", "--set", "driver.popsize=2", "--generations", "1",
                 "--set", 'logging.groups=["body_poses"]']) == 0
    mot = tmp_path / "best.mot"
    assert main(["export", str(out), "--rollout", "0", "--format", "mot", "--out", str(mot)]) == 0
    header, names, data = export.read_storage(mot)
    assert "lKnee_x" in names and data.shape[0] == int(header["nRows"]) > 1
    knee = data[:, names.index("lKnee_x")]
    assert np.ptp(knee) > 1.0                                          # degrees: the knee moves
