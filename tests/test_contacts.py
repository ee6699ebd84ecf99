import dataclasses

import numpy as np
import pytest

from lunarlab.contacts import LEGS, pieces_touched, replay_contacts
from lunarlab.envs import Perturbation, make_env
from lunarlab.rollout import heuristic_policy, run_episode


@pytest.fixture(scope="module")
def slid():
    """Training seed 8: the hand-written controller touches down moving sideways and slides over the pad."""
    return run_episode(heuristic_policy, 8)


def test_replay_reads_the_observations_flags_and_the_physics(slid):
    record = replay_contacts(slid)
    assert len(record) == 2 * len(slid)
    assert list(record["step"][::2]) == list(range(1, len(slid) + 1))
    flags = record.pivot(index="step", columns="leg", values="flag")[list(LEGS)].to_numpy()
    np.testing.assert_array_equal(flags, slid.observations[1:, 6:8] > 0)
    # the flight lands: at rest, both feet are on the ground in the physics
    assert slid.outcome == "landed"
    assert (record[record["step"] == len(slid)]["pieces"] > 0).all()


def test_the_flag_reads_zero_for_a_leg_that_stands_on_one_piece_of_ground(slid):
    record = replay_contacts(slid)
    wrong = record[record["wrong"]]
    assert len(wrong) > 10
    assert not wrong["flag"].any() and (wrong["pieces"] == 1).all()
    # and it is never wrong while both agree the leg is in the air
    air = record[record["pieces"] == 0]
    assert not air["flag"].any()


def test_a_lander_high_above_the_ground_touches_nothing():
    env = make_env()
    env.reset(seed=0)
    assert pieces_touched(env) == (0, 0)
    env.close()


def test_a_replay_that_departs_from_the_record_says_so(slid):
    other = slid.actions.copy()
    other[50] = (other[50] + 2) % 4                  # one action changed: the replay parts at the next step
    with pytest.raises(ValueError, match="departs from the episode at step 51"):
        replay_contacts(dataclasses.replace(slid, actions=other))
    windy = run_episode(heuristic_policy, 3, perturbation=Perturbation(wind_power=10.0, turbulence_power=1.0))
    with pytest.raises(ValueError, match="does not start where the episode does"):
        replay_contacts(windy)                       # flown in wind, replayed in calm air
    with pytest.raises(ValueError, match="does not start where the episode does"):
        replay_contacts(dataclasses.replace(slid, seed=9))
    replay_contacts(windy, Perturbation(wind_power=10.0, turbulence_power=1.0))   # its own condition: fine


def test_the_figure_marks_every_wrong_flag(slid):
    import matplotlib

    matplotlib.use("Agg")
    from lunarlab import plots

    record = replay_contacts(slid)
    fig = plots.contact_flags(record, "seed 8")
    marks = [len(ax.lines[-1].get_xdata()) for ax in fig.axes]      # the last line of a row: its wrong flags
    assert marks == [int(record[record["leg"] == leg]["wrong"].sum()) for leg in LEGS]
    assert fig.axes[0].get_ylabel() == "right leg"


def test_the_first_leg_flag_is_the_leg_on_the_plus_x_side():
    env = make_env()
    env.reset(seed=0)
    u = env.unwrapped
    assert LEGS == ("right", "left")
    assert u.legs[0].position.x > u.lander.position.x > u.legs[1].position.x
    env.close()
