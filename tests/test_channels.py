"""One channel registry (simkit.channels: names, per-step shapes, dtype, unit), which the run-file
format shares (storage.schema); what a rollout records matches it; a controller family's group
that clashes with another is one line."""
import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from simkit import channels
from storage import schema
from storage.geometry import dims, from_biped


def test_every_channel_has_a_dtype_a_unit_and_known_dims():
    for group, chans in channels.GROUPS.items():
        for c in chans:
            assert channels.CHANNELS[c.name] is c, c.name
            assert np.dtype(c.dtype).kind in "fi" and isinstance(c.unit, str) and c.doc, c.name
            assert set(c.shape) <= set(channels.MODEL_DIMS) | set(channels.DIMS), c.name
    assert sum(map(len, channels.GROUPS.values())) == len(channels.CHANNELS)


def test_the_run_file_format_shares_simkits_registry():
    """Shared, not copied: a group a family registers later is in the format's tables too."""
    assert schema.GROUPS is channels.GROUPS and schema.CHANNELS is channels.CHANNELS
    assert schema.FIXED_DIMS is channels.DIMS and schema.MUSCLE_GROUPS is channels.MUSCLE_GROUPS
    assert schema.TIME.shape == () and schema.TIME.name == channels.TIME


def test_a_family_group_may_not_take_another_groups_name_channel_or_dim():
    mine = channels.Channel("body_pos", (), "f4", "", "a clash")
    read = lambda params, data: {}                                    # noqa: E731
    with pytest.raises(MusclegaitError, match="'com' is a shipped group"):
        channels.register_group("com", (), family="simbicon", read=read)
    with pytest.raises(MusclegaitError, match="channel 'body_pos' is another group's"):
        channels.register_group("mine", (mine,), family="simbicon", read=read)
    with pytest.raises(MusclegaitError, match="dim 'foot' has other labels"):
        channels.register_group("mine", (), family="simbicon", read=read, dims={"foot": ("a",)})
    odd = channels.Channel("odd", ("legs",), "f4", "", "an undeclared dim")
    with pytest.raises(MusclegaitError, match="unknown dim 'legs'"):
        channels.register_group("mine", (odd,), family="simbicon", read=read)
    assert "mine" not in channels.GROUPS and "odd" not in channels.CHANNELS


def test_a_recorded_rollout_has_every_channel_in_its_declared_shape_and_kind():
    """2 bipeds, 0.1 s at 200 Hz, every group a torque-driven rollout records."""
    gait = load_gait("fWalk")
    model = simkit.build(gait)
    groups = simkit.rollout_channel_groups(model)
    assert set(groups) == set(channels.GROUPS) - set(channels.MUSCLE_GROUPS) and "com" in groups
    res = simkit.rollout(model, [gait.controller] * 2, 0.1, record=simkit.Record(groups, 200.0))
    size = dims(from_biped(gait.biped))
    traj = res[1].trajectory
    assert set(traj) == {channels.TIME} | {c.name for g in groups for c in channels.GROUPS[g]}
    for name, values in traj.items():
        stored = schema.CHANNELS.get(name, schema.TIME)
        assert values.shape == (21,) + schema.resolve_shape(stored.shape, size), name
        assert values.dtype.kind == np.dtype(stored.dtype).kind, name
        assert np.isfinite(values).all(), name


def test_a_muscle_group_cannot_be_recorded_without_muscles():
    gait = load_gait("fWalk")
    model = simkit.build(gait)
    with pytest.raises(MusclegaitError, match="cannot record channel group 'activations'"):
        simkit.rollout(model, [gait.controller], 0.01, record=simkit.Record(("com", "activations")))


def test_a_family_group_is_recorded_by_its_family_only():
    from gaits.muscles import load_muscles
    gait = load_gait("fWalk")
    model = simkit.build(gait, muscles=load_muscles("elbow-pair", gait.biped), engine="numpy")
    assert "reflex_terms" in simkit.rollout_channel_groups(model)
    assert "reflex_terms" not in channels.recordable_groups(model, "simbicon")
    with pytest.raises(MusclegaitError, match="'reflex_terms' records a reflex controller "
                                              r"\(this rollout's controller is simbicon\)"):
        simkit.rollout(model, [gait.controller], 0.01, record=simkit.Record(("com", "reflex_terms")))
