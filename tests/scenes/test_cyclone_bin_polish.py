"""The cyclone bin's and the chase's particle problems polish at full size
(``settings.polish``); the small problems, the leaves and the solid bin do not; a scene
file keeps the setting."""

import pytest

from aerodiff import io, scenes
from aerodiff.scenes._cyclone_bin import PARTICLE_POLISH_STEPS


def test_the_full_size_particle_problem_polishes_and_no_other(tmp_path):
    problem = scenes.problem("cyclone_bin", body="particles", n=2)  # not small
    goal = problem.targets[0]
    assert problem.settings.polish == PARTICLE_POLISH_STEPS == 20
    assert problem.solve_kwargs()["polish"] == 20
    assert goal.name == "mouth" and goal.inside_rate == 0.0 and goal.robust_scale is None
    for options in ({"small": True}, {"solid": True}, {"body": "leaves"}):
        options = {"body": "particles", "n": 2, **options}
        assert scenes.problem("cyclone_bin", **options).settings.polish == 0
    # the chase's particles too (its mouth rides on the rig), not its leaves
    assert scenes.problem("chase", body="particles", n=2).settings.polish == 20
    assert scenes.problem("chase", body="leaves", n=2).settings.polish == 0
    path = tmp_path / "polished.toml"
    io.save(problem, path)
    assert "polish = 20" in path.read_text() and io.load(path).settings.polish == 20
    path.write_text(path.read_text().replace("polish = 20", "polish = -2"))
    with pytest.raises(io.SceneFileError, match=r"\[solve\].*polish.*must be >= 0"):
        io.load(path)
