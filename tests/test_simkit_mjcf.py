"""The MuJoCo peer of `bench` is the same biped: MJCF export vs our dynamics and contacts."""
import json

import numpy as np
import pytest

from gaits.library import load_biped
from simkit import dynamics, kinematics
from simkit.build import build
from simkit.mjcf import to_mjcf

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is the speed peer (bench extra)")


def coordinate_maps(model, mj):
    """Index arrays: our q[i] = MuJoCo qpos[qmap[i]], our qd[i] = MuJoCo qvel[vmap[i]].
    Same conventions (free joint: world linear, local angular velocity; w-first quaternions;
    a universal joint = hinge b then hinge a), but MuJoCo orders joints depth-first."""
    qmap, vmap = np.zeros(model.nq, int), np.zeros(model.nv, int)
    root = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, "root")
    qmap[:7] = mj.jnt_qposadr[root] + np.arange(7)
    vmap[:6] = mj.jnt_dofadr[root] + np.arange(6)
    for k, name in enumerate(model.joint_names):
        parts = [name] if mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0 else [name + "_b", name + "_a"]
        qs = [mj.jnt_qposadr[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, p)] for p in parts]
        vs = [mj.jnt_dofadr[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, p)] for p in parts]
        sl = model.q_index[k]
        if len(parts) == 1 and sl.stop - sl.start == 4:
            qmap[sl], vmap[model.dof_index[k]] = qs[0] + np.arange(4), vs[0] + np.arange(3)
        else:
            qmap[sl], vmap[model.dof_index[k][:len(parts)]] = qs, vs
    return qmap, vmap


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
    assert [r["batch"] for r in rows] == [1, 4]
    for r in rows:
        assert r["steps_per_s"] > 0 and r["mujoco_steps_per_s"] > 0
        assert np.isclose(r["ratio"], r["steps_per_s"] / r["mujoco_steps_per_s"])


def test_bench_stages_lists_every_stage(capsys):
    from optimize.cli import main
    assert main(["bench", "--stages", "--batch", "2", "--repeat", "1", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["batch"] == 2
    for stage in ("kinematics", "contact", "limits", "aba", "integrate", "controller"):
        assert row[stage] > 0
