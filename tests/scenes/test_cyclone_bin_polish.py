"""The cyclone bin's particle problem polishes at full size (its goal asks solve() for the
stage); the test size and the solid bin do not."""

from aerodiff import scenes
from aerodiff.scenes._cyclone_bin import PARTICLE_POLISH_STEPS


def test_the_full_size_particle_problem_polishes_and_no_other():
    goal = scenes.problem("cyclone_bin", body="particles", n=2).targets[0]  # not small
    assert goal.name == "mouth" and goal.polish_steps == PARTICLE_POLISH_STEPS == 20
    assert goal.inside_rate == 0.0 and goal.robust_scale is None  # its own residual first
    for options in ({"small": True}, {"solid": True}):
        options = {"body": "particles", "n": 2, **options}
        assert scenes.problem("cyclone_bin", **options).targets[0].polish_steps == 0
