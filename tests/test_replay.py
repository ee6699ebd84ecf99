"""The replay machinery of the DQN expert, against hand-computed values."""

import numpy as np
import pytest

from lunarlab.dqn import NStepWriter, ReplayBuffer


def obs(i):
    """A recognisable observation: every entry equals i."""
    return np.full(8, float(i), np.float32)


def stored(buffer):
    n = len(buffer)
    return [dict(obs=buffer.obs[i][0], action=int(buffer.action[i]), ret=float(buffer.ret[i]),
                 next=buffer.next_obs[i][0], done=float(buffer.done[i]), discount=float(buffer.discount[i]))
            for i in range(n)]


def rows_are(actual, expected):
    """Row by row, equal up to float32 storage."""
    return len(actual) == len(expected) and all(
        a == pytest.approx(e, rel=1e-6) for a, e in zip(actual, expected))


def fly(writer, rewards, end):
    """Steps 0..k-1 with the given rewards; the last step ends the episode as ``end`` says."""
    for t, r in enumerate(rewards):
        last = t == len(rewards) - 1
        writer.step(obs(t), t % 4, r, obs(t + 1), terminated=last and end == "terminated",
                    truncated=last and end == "truncated")


def test_n_step_sums_cross_no_termination():
    buffer = ReplayBuffer(10, np.random.default_rng(0))
    writer = NStepWriter(buffer, n=3, gamma=0.5)
    fly(writer, [1.0, 2.0, 4.0, 8.0], end="terminated")
    rows = stored(buffer)
    # s0 is a full 3-step return, bootstrapped from s3 with gamma^3
    assert rows[0] == pytest.approx(dict(obs=0, action=0, ret=1 + 0.5 * 2 + 0.25 * 4, next=3, done=0.0, discount=0.125))
    # the termination flushes s1, s2, s3 with shorter sums, never bootstrapped, never past the end
    assert rows[1] == pytest.approx(dict(obs=1, action=1, ret=2 + 0.5 * 4 + 0.25 * 8, next=4, done=1.0, discount=0.125))
    assert rows[2] == pytest.approx(dict(obs=2, action=2, ret=4 + 0.5 * 8, next=4, done=1.0, discount=0.25))
    assert rows[3] == pytest.approx(dict(obs=3, action=3, ret=8.0, next=4, done=1.0, discount=0.5))
    assert len(buffer) == 4 and writer.pending == []
    # the next episode starts clean: its first sum holds none of the old rewards
    writer.step(obs(10), 1, 100.0, obs(11), False, False)
    writer.step(obs(11), 1, 0.0, obs(12), False, False)
    writer.step(obs(12), 1, 0.0, obs(13), False, False)
    assert stored(buffer)[4] == pytest.approx(dict(obs=10, action=1, ret=100.0, next=13, done=0.0, discount=0.125))


def test_truncation_is_bootstrapped_unless_told_otherwise():
    for terminal, done in ((False, 0.0), (True, 1.0)):
        buffer = ReplayBuffer(10, np.random.default_rng(0))
        writer = NStepWriter(buffer, n=3, gamma=0.5, truncation_is_terminal=terminal)
        fly(writer, [1.0, 2.0], end="truncated")
        rows = stored(buffer)
        assert rows_are(rows, [dict(obs=0, action=0, ret=1 + 0.5 * 2, next=2, done=done, discount=0.25),
                               dict(obs=1, action=1, ret=2.0, next=2, done=done, discount=0.5)])


def test_one_step_writer_is_plain_q_learning_data():
    buffer = ReplayBuffer(10, np.random.default_rng(0))
    writer = NStepWriter(buffer, n=1, gamma=0.9)
    fly(writer, [3.0, -1.0], end="terminated")
    assert rows_are(stored(buffer), [dict(obs=0, action=0, ret=3.0, next=1, done=0.0, discount=0.9),
                                     dict(obs=1, action=1, ret=-1.0, next=2, done=1.0, discount=0.9)])


def test_buffer_wraps_around_and_samples_only_what_it_holds():
    buffer = ReplayBuffer(3, np.random.default_rng(0))
    for i in range(5):
        buffer.add(obs(i), i % 4, float(i), obs(i + 1), 0.0, 0.99)
        assert len(buffer) == min(i + 1, 3)
    # items 3 and 4 overwrote the two oldest slots; item 2 is still in the last one
    assert [float(x) for x in buffer.ret] == [3.0, 4.0, 2.0]
    assert buffer.full and buffer.pos == 2
    o, a, ret, next_o, done, discount = buffer.sample(2000)
    assert set(ret.tolist()) == {2.0, 3.0, 4.0}
    assert (o[:, 0] == ret).all() and (next_o[:, 0] == ret + 1).all()
    assert o.shape == (2000, 8) and a.dtype.is_floating_point is False


def test_partly_filled_buffer_never_samples_empty_slots():
    buffer = ReplayBuffer(100, np.random.default_rng(1))
    buffer.add(obs(7), 2, 5.0, obs(8), 1.0, 0.9)
    o, a, ret, *_ = buffer.sample(50)
    assert (ret == 5.0).all() and (a == 2).all()


@pytest.mark.parametrize("n", [2, 3, 5])
def test_every_step_becomes_exactly_one_transition(n):
    buffer = ReplayBuffer(100, np.random.default_rng(0))
    writer = NStepWriter(buffer, n=n, gamma=0.99)
    fly(writer, list(range(7)), end="terminated")
    assert sorted(float(x) for x in buffer.obs[:len(buffer), 0]) == list(range(7))
