"""Compile SimBiCon controllers (gaits.schema.Controller) into batched arrays.

`compile_controllers(model, controllers)` checks that the B controllers share one structure
(states, trajectories, components, axes, knot counts, feedback placement) and returns the
ControlSpec (static structure shared by the batch, `structure.compile_spec`) and the
ControlParams (per-biped values, `values.compile_params`).
Reference: SimBiCon notes (docs/simbicon.md) §2.2, §4, §8.
"""
from __future__ import annotations

from gaits.errors import MusclegaitError
from gaits.schema import Controller
from simkit.control.params import ControlParams
from simkit.control.spec import ControlSpec
from simkit.control.structure import compile_spec
from simkit.control.values import compile_params


def _structure(c: Controller) -> list[tuple[str, object]]:
    """A flat list of (where, value) describing everything that must be shared by a batch."""
    out = [("number of states", len(c.states)),
           ("start_state", c.start_state), ("starting_stance", c.starting_stance)]
    for si, st in enumerate(c.states):
        w = f"state {si}"
        out += [(f"{w} index", st.index), (f"{w} next_state", st.next_state),
                (f"{w} transition", st.transition), (f"{w} stance", st.stance)]
        for nm in ("d_traj_x", "d_traj_z", "v_traj_x", "v_traj_z"):
            out.append((f"{w} {nm} knot count", len(getattr(st, nm))))
        out.append((f"{w} number of trajectories", len(st.trajectories)))
        for ti, tr in enumerate(st.trajectories):
            wt = f"{w} trajectory {ti}"
            out += [(f"{wt} joint", tr.joint), (f"{wt} ({tr.joint}) character_frame", tr.character_frame),
                    (f"{wt} ({tr.joint}) strength knot count", len(tr.strength)),
                    (f"{wt} ({tr.joint}) number of components", len(tr.components))]
            for ci, co in enumerate(tr.components):
                wc = f"{wt} ({tr.joint}) component {ci}"
                out += [(f"{wc} axis", tuple(co.axis)), (f"{wc} reverse_on", co.reverse_on),
                        (f"{wc} knot count", len(co.knots)),
                        (f"{wc} has feedback", co.feedback is not None)]
                if co.feedback is not None:
                    out.append((f"{wc} feedback axis", tuple(co.feedback.axis)))
    return out


def _check_same_structure(controllers) -> None:
    ref = _structure(controllers[0])
    for i, c in enumerate(controllers[1:], 1):
        got = _structure(c)
        for (wr, vr), (wg, vg) in zip(ref, got):
            if wr != wg or vr != vg:
                where = wr if wr == wg else f"{wr} / {wg}"
                raise MusclegaitError(
                    f"controllers in one batch must share their structure: controller {i} "
                    f"({c.name!r}) differs from controller 0 ({controllers[0].name!r}) at "
                    f"{where}: {vg!r} instead of {vr!r}")
        if len(ref) != len(got):
            raise MusclegaitError(
                f"controllers in one batch must share their structure: controller {i} "
                f"({c.name!r}) differs from controller 0 ({controllers[0].name!r})")


def compile_controllers(model, controllers) -> tuple[ControlSpec, ControlParams]:
    """Controllers (one per biped, same structure) -> (ControlSpec, ControlParams).

    model: needs body_names, joint_names, joint_parent (nj,), joint_child (nj,), foot_bodies
    (2, 2), nb, nj."""
    controllers = list(controllers)
    if not controllers:
        raise MusclegaitError("compile_controllers needs at least one controller")
    for c in controllers:
        if not isinstance(c, Controller):
            raise MusclegaitError(f"expected a gaits.schema.Controller, got {type(c).__name__}")
    _check_same_structure(controllers)
    spec = compile_spec(model, controllers[0])
    return spec, compile_params(spec, controllers)
