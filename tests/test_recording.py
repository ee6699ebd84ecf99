"""Recorded landings: the GIF shows the same episode the evaluation protocol flies, and stays small."""

import imageio.v3 as iio
import numpy as np
import pytest

from lunarlab import recording
from lunarlab.rollout import heuristic_policy, run_episode

SEED = 123


@pytest.fixture(scope="module")
def flight():
    return recording.fly_and_render(heuristic_policy, SEED)


def test_rendered_flight_is_the_evaluated_episode(flight):
    episode, frames = flight
    reference = run_episode(heuristic_policy, SEED)
    assert np.array_equal(episode.actions, reference.actions)
    assert episode.ret == pytest.approx(reference.ret)
    assert episode.outcome == reference.outcome
    assert len(frames) == len(episode) + 1
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3


def test_record_writes_a_looping_gif_under_the_limit(tmp_path):
    rec = recording.record(heuristic_policy, SEED, tmp_path / "landing.gif")
    data = rec.path.read_bytes()
    assert data[:6] in (b"GIF87a", b"GIF89a")
    assert rec.size_bytes == len(data) <= recording.MAX_BYTES
    frames = iio.imread(rec.path, index=None)
    assert 10 < frames.shape[0] <= rec.frames_kept    # the encoder may merge identical frames (at rest)
    assert frames.shape[1:3] == (200, 300)           # half of the 400 x 600 render
    assert "return" in rec.caption("heuristic") and rec.outcome in rec.caption("heuristic")


def test_replaying_actions_reproduces_the_episode(flight):
    episode, _ = flight
    replayed, frames = recording.fly_and_render(None, SEED, actions=episode.actions)
    assert np.array_equal(replayed.actions, episode.actions) and replayed.ret == episode.ret
    assert replayed.outcome == episode.outcome and len(frames) == len(episode) + 1
    with pytest.raises(ValueError, match="actions to replay"):
        recording.fly_and_render(None, SEED)


def test_kept_frames_end_on_the_last_frame():
    frames = [np.full((2, 2, 3), i, dtype=np.uint8) for i in range(7)]
    assert [int(f[0, 0, 0]) for f in recording.kept_frames(frames, 2)] == [0, 2, 4, 6]
    assert [int(f[0, 0, 0]) for f in recording.kept_frames(frames, 4)] == [0, 4, 6]


def test_a_tight_byte_limit_keeps_fewer_frames_or_refuses(tmp_path):
    full = recording.record(heuristic_policy, SEED, tmp_path / "full.gif")
    smaller = recording.record(heuristic_policy, SEED, tmp_path / "small.gif", max_bytes=full.size_bytes - 1)
    assert smaller.frames_kept < full.frames_kept and smaller.size_bytes < full.size_bytes
    with pytest.raises(ValueError, match="limit"):
        recording.record(heuristic_policy, SEED, tmp_path / "tiny.gif", max_bytes=100)


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match=".gif"):
        recording.record(heuristic_policy, SEED, tmp_path / "landing.mp4")
    with pytest.raises(ValueError, match="every"):
        recording.encode_gif([np.zeros((4, 4, 3), np.uint8)], every=0)


def test_scored_landing_is_the_lockstep_episode_and_is_cached(tmp_path, monkeypatch):
    from lunarlab.rollout import run_episodes

    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path / "cache"))
    seeds = [SEED, SEED + 1, SEED + 2]
    landing = recording.scored_landing(heuristic_policy, "h", SEED + 1, seeds, name="heuristic")
    reference = run_episodes(heuristic_policy, seeds)[1]
    assert landing["ret"] == pytest.approx(reference.ret) and landing["outcome"] == reference.outcome
    assert landing["gif"][:6] in (b"GIF87a", b"GIF89a") and len(landing["gif"]) <= recording.MAX_BYTES
    assert landing["steps"] == len(reference) and "return" in landing["caption"]
    assert len(list((tmp_path / "cache").glob("landing-heuristic-*.pt"))) == 1
    again = recording.scored_landing(heuristic_policy, "h", SEED + 1, seeds, name="heuristic")
    assert again["gif"] == landing["gif"]
    with pytest.raises(ValueError, match="not among"):
        recording.scored_landing(heuristic_policy, "h", 5, seeds)
