"""Fixtures shared by several test files."""
import pytest


@pytest.fixture(scope="session")
def muscle_run(tmp_path_factory):
    """A run file of a 12 s muscle-56 fWalk (`musclegait simulate`) with the channel groups gait
    analysis needs (q_qd, contact, controller, body_poses)."""
    from optimize.simulation import simulate
    path = tmp_path_factory.mktemp("muscle_run") / "m56.h5"
    out = simulate("fWalk", 12.0, actuation="muscle-56", out=str(path),
                   groups=("q_qd", "contact", "controller", "body_poses"))
    assert out["survived"]
    return path
