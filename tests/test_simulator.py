import copy

import numpy as np
import pytest

from lunarlab.envs import MAX_STEPS, Perturbation, make_env, training_seeds
from lunarlab.rollout import heuristic_policy, run_episode
from lunarlab.simulator import (SOLVER_ITERATIONS, Simulator, deepcopy_fails, hover_policy, replay_drift, restore,
                                snapshot)

WINDY = Perturbation(wind_power=10.0, turbulence_power=1.0)


@pytest.mark.parametrize("perturbation,iterations", [(None, SOLVER_ITERATIONS), (WINDY, SOLVER_ITERATIONS),
                                                    (None, (15, 5))], ids=["calm", "wind-turbulence", "fast-solver"])
def test_free_flight_replay_matches_for_300_steps_on_20_seeds(perturbation, iterations):
    worst = []
    for seed in training_seeds(20):
        episode = run_episode(hover_policy, seed, perturbation=perturbation, max_steps=360)
        assert len(episode) == 360 and not episode.observations[:, 6:].any(), "the hover must stay airborne"
        drift = replay_drift(seed, episode.actions, perturbation, start=50, iterations=iterations)
        assert len(drift["diff"]) >= 300
        worst.append(drift["diff"][:300].max())
    assert max(worst) < 1e-3, worst


@pytest.mark.parametrize("iterations", [SOLVER_ITERATIONS, (15, 5)], ids=["full-solver", "fast-solver"])
def test_contact_drift_is_measured_and_landings_keep_their_outcome(iterations):
    reports = []
    for seed in training_seeds(8):
        episode = run_episode(heuristic_policy, seed)
        drift = replay_drift(seed, episode.actions, start=10, iterations=iterations)
        contact = drift["first_contact"]
        assert contact is not None, "the heuristic lands, so a leg touches"
        before = drift["diff"][: contact - 11]
        assert before.max() < 1e-3                       # free flight up to the touch
        assert drift["end_real"] == len(episode)
        reports.append(drift)
    # after contact the copy may drift (no warm-start impulses, no sleep timer): measured, not zero-asserted
    ends = [(d["end_real"], d["end_copy"]) for d in reports]
    assert all(d["final_copy"] in (None, d["final_real"]) for d in reports), ends


@pytest.mark.parametrize("perturbation", [None, WINDY], ids=["calm", "wind-turbulence"])
def test_simulator_step_is_gymnasiums_step_bit_for_bit(perturbation):
    """From the same reset and the same noise, the lean step flies whole landings exactly as
    Gymnasium's step does: every observation, reward and ending, leg contacts and rest included."""
    steps, landed, touching = 0, 0, 0
    for seed in training_seeds(6):
        env = make_env(perturbation)
        obs, _ = env.reset(seed=seed)
        sim = Simulator(seed, perturbation, rng=copy.deepcopy(env.unwrapped.np_random))
        while True:
            action = int(np.argmax(heuristic_policy(obs[None])[0]))
            obs, reward, terminated, truncated, _ = env.step(action)
            sim_obs, sim_reward, sim_terminated, sim_truncated = sim.step(action)
            assert np.array_equal(sim_obs, obs) and sim_reward == reward, (seed, steps)
            assert (sim_terminated, sim_truncated) == (terminated, truncated), (seed, steps)
            steps += 1
            touching += bool(obs[6] or obs[7])
            if terminated or truncated:
                break
        landed += reward == 100
        env.close()
        sim.close()
    assert landed >= 3 and touching > 100 and steps > 1000, (landed, touching, steps)


def test_restore_rewinds_the_real_env_including_its_step_count():
    env = make_env()
    env.reset(seed=3)
    for _ in range(20):
        env.step(2)
    snap = snapshot(env)
    rng_state = env.unwrapped.np_random.bit_generator.state
    first = [env.step(a)[0] for a in (2, 1, 0, 3, 2)]
    restore(env, snap)
    env.unwrapped.np_random.bit_generator.state = rng_state
    again = [env.step(a)[0] for a in (2, 1, 0, 3, 2)]
    assert np.max(np.abs(np.array(first) - np.array(again))) < 1e-4
    assert snapshot(env).steps == 25


def test_simulator_truncates_at_the_time_limit():
    sim = Simulator(5)
    env = make_env()
    env.reset(seed=5)
    snap = snapshot(env)._replace(steps=MAX_STEPS - 2)
    sim.restore(snap)
    assert sim.step(0)[3] is False
    obs, reward, terminated, truncated = sim.step(0)
    assert truncated and not terminated


def test_simulator_noise_is_its_own():
    env = make_env()
    env.reset(seed=7)
    snap = snapshot(env)

    def lookahead():
        sim = Simulator(7, rng=123)
        sim.restore(snap)
        return np.array([sim.step(2)[0] for _ in range(30)])

    a = lookahead()
    env.unwrapped.np_random.random(1000)     # the real world's noise moves on
    b = lookahead()
    assert np.array_equal(a, b)
    sim = Simulator(7, rng=124)
    sim.restore(snap)
    c = np.array([sim.step(2)[0] for _ in range(30)])
    assert not np.array_equal(a, c), "another generator draws other engine noise"


def test_simulator_rejects_bad_iterations():
    with pytest.raises(ValueError, match="iterations"):
        Simulator(1, iterations=(0, 5))


def test_snapshot_needs_a_reset_env_and_deepcopy_is_no_copy():
    with pytest.raises(ValueError, match="reset"):
        snapshot(make_env())
    message = deepcopy_fails()
    assert message.startswith("AssertionError")
