"""Export a simkit Model to MuJoCo's MJCF: the speed peer of `musclegait bench`.

Same bodies, masses, inertias, joints (a universal joint becomes two hinges, b then a) and the
same contact spheres on the feet; other shapes do not collide (as in simkit)."""
from __future__ import annotations

import numpy as np

from simkit.types import BALL, HINGE, Model


def _v(x) -> str:
    return " ".join(f"{float(c):.9g}" for c in np.ravel(x))


def to_mjcf(model: Model, *, stiffness: float = 0.0, damping: float = 0.0) -> str:
    """MJCF text; `stiffness`/`damping` add joint springs toward the reference pose."""
    children = {i: [] for i in range(model.nb)}
    for j in range(model.nj):
        children[model.joint_parent[j]].append(j)
    spheres = {b: [] for b in range(model.nb)}
    for k, b in enumerate(model.sphere_body):
        spheres[int(b)].append(k)

    def body_xml(b: int, j: int | None, indent: str) -> str:
        name = model.body_names[b]
        if j is None:
            pos = model.q_ref[:3]
            joints = f'{indent}  <freejoint name="root"/>\n'
        else:
            pos = model.parent_pos[j] - model.child_pos[j]      # child CoM in the parent frame
            jname, at = model.joint_names[j], _v(model.child_pos[j])
            extra = f' stiffness="{stiffness}" damping="{damping}" armature="{model.armature[6]}"'
            if model.joint_type[j] == BALL:
                joints = f'{indent}  <joint name="{jname}" type="ball" pos="{at}"{extra}/>\n'
            elif model.joint_type[j] == HINGE:
                joints = f'{indent}  <joint name="{jname}" type="hinge" pos="{at}" axis="{_v(model.axes_child[j][:, 0])}"{extra}/>\n'
            else:
                joints = (f'{indent}  <joint name="{jname}_b" type="hinge" pos="{at}" axis="{_v(model.axes_parent[j][:, 0])}"{extra}/>\n'
                          f'{indent}  <joint name="{jname}_a" type="hinge" pos="{at}" axis="{_v(model.axes_child[j][:, 1])}"{extra}/>\n')
        out = f'{indent}<body name="{name}" pos="{_v(pos)}">\n{joints}'
        out += f'{indent}  <inertial pos="0 0 0" mass="{model.body_mass[b]}" diaginertia="{_v(model.body_inertia[b])}"/>\n'
        for k in spheres[b]:
            out += f'{indent}  <geom type="sphere" pos="{_v(model.sphere_pos[k])}" size="{model.sphere_radius[k]}"/>\n'
        for jj in children[b]:
            out += body_xml(int(model.joint_child[jj]), jj, indent + "  ")
        return out + f"{indent}</body>\n"

    mu = model.contact["mu_static"]
    return f"""<mujoco model="{model.biped.name}">
  <option timestep="{model.dt}" gravity="0 {-model.gravity} 0" integrator="Euler"/>
  <default><geom condim="3" friction="{mu} 0.005 0.0001"/></default>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 1" zaxis="0 1 0"/>
{body_xml(0, None, "    ")}  </worldbody>
</mujoco>
"""
