"""The MuJoCo peer of `bench` is the same biped: MJCF export vs our dynamics and contacts."""
import json

import numpy as np
import pytest

from gaits.library import load_biped
from simkit import dynamics, kinematics
from simkit.build import build
from simkit.mjcf import to_mjcf

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is the speed peer (bench extra)")
from optimize.bench.mujoco_peer import coordinate_maps  # noqa: E402


def test_exported_model_has_our_accelerations_on_random_states():
    model = build(load_biped("bipV2"))
    mj = mujoco.MjModel.from_xml_string(to_mjcf(model))
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    data = mujoco.MjData(mj)
    assert (mj.nq, mj.nv) == (model.nq, model.nv)
    assert np.isclose(mj.body_mass.sum(), model.total_mass)
    qmap, vmap = coordinate_maps(model, mj)
    assert np.array_equal(mj.qpos0[qmap], model.q_ref)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(10):
        qpos = mj.qpos0.copy()
        mujoco.mj_integratePos(mj, qpos, rng.normal(size=model.nv), 1.0)
        qvel, tau = rng.normal(size=model.nv), rng.normal(size=model.nv) * 10
        data.qpos[:], data.qvel[:], data.qfrc_applied[:] = qpos, qvel, tau
        mujoco.mj_forward(mj, data)
        kin = kinematics.forward_kinematics(model, qpos[qmap][None], qvel[vmap][None])
        ours = dynamics.aba(model, kin, tau[vmap][None], np.zeros((1, model.nb, 6)), model.armature)[0]
        worst = max(worst, np.abs(ours - data.qacc[vmap]).max() / max(1.0, np.abs(data.qacc).max()))
    assert worst < 1e-8


def test_bench_json_rows(capsys):
    from optimize.cli import main
    assert main(["bench", "--batch", "1,4", "--steps", "20", "--repeat", "1", "--kinds", "passive", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["engine"], r["batch"]) for r in rows] == [("compiled", 1), ("compiled", 4), ("numpy", 1), ("numpy", 4)]
    for r in rows:
        assert r["steps_per_s"] > 0 and r["mujoco_steps_per_s"] > 0
        assert np.isclose(r["ratio"], r["steps_per_s"] / r["mujoco_steps_per_s"])
        assert r["contacts"] >= 2 and r["mujoco_contacts"] >= 2     # standing on the foot spheres


def test_mujoco_walks_the_exported_biped_under_our_controller():
    """The bench's MyoAssist-style peer: MuJoCo steps fWalk's biped, our SimBiCon controller
    computes its torques every step; over its first second it walks forward as ours does."""
    from gaits.library import load_gait
    from optimize.bench.mujoco_peer import with_controller
    row = with_controller(load_gait("fWalk"), 2000, 1)
    assert row["steps_per_s"] > 0 and row["contacts"] >= 2
    assert 0.5 < row["distance"] < 1.5


def test_bench_stages_lists_every_stage(capsys):
    from optimize.cli import main
    assert main(["bench", "--stages", "--batch", "2", "--repeat", "1", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["engine"], r["batch"]) for r in rows] == [("compiled", 2), ("numpy", 2)]
    for row in rows:
        for stage in ("kinematics", "contact", "limits", "aba", "integrate", "controller"):
            assert row[stage] > 0
    assert rows[0]["muscles"] > 0
