"""Landings you can watch: one episode of an agent, rendered and saved as an animated GIF.

The episode is flown exactly as the evaluation protocol flies it (greedy
actions, one seed, the same physics), in an environment that also renders
each frame (``render_mode="rgb_array"``, no window: SDL's dummy video driver).
The frames are shrunk and written with ``imageio`` as a looping GIF, a single
self-contained file that any browser plays offline. Files stay under
:data:`MAX_BYTES`: if a long episode (a hover lasts 1000 steps) makes the file
too big, fewer frames are kept and the file is written again.
"""

from __future__ import annotations

import dataclasses
import io
import os
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from .envs import MAX_STEPS, Perturbation, make_env
from .rollout import Agent, Episode, greedy_actions, run_episodes

MAX_BYTES = 2_000_000   # the limit for one animation
FPS = 50                # LunarLander's own frame rate


@dataclasses.dataclass(frozen=True)
class Recording:
    """A recorded episode: where the GIF lies, and what happened in it."""

    path: Path
    episode: Episode
    frames_kept: int
    size_bytes: int

    @property
    def ret(self) -> float:
        return self.episode.ret

    @property
    def outcome(self) -> str:
        return self.episode.outcome

    def caption(self, name: str) -> str:
        """One line for the page: who flew, on which seed, the return and the outcome."""
        return caption(name, self.episode.seed, self.ret, self.outcome, len(self.episode))


def caption(name: str, seed: int, ret: float, outcome: str, steps: int) -> str:
    return f"{name}, seed {seed}: return {ret:.1f}, {outcome} after {steps} steps"


def fly_and_render(agent: Agent | None, seed: int, perturbation: Perturbation | Mapping | None = None,
                   max_steps: int = MAX_STEPS, actions: Sequence[int] | None = None
                   ) -> tuple[Episode, list[np.ndarray]]:
    """One greedy episode on ``seed`` with every frame rendered (the first frame is the reset).

    With ``actions`` (an episode's recorded actions) the episode is replayed instead of flown:
    the world is deterministic given the seed and the actions, so the replay is that episode
    exactly, even where a policy's floating-point ties would break differently when it is
    asked about one observation instead of a batch."""
    if agent is None and actions is None:
        raise ValueError("fly_and_render needs an agent to fly or the actions to replay")
    if actions is not None:
        max_steps = len(actions)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    env = make_env(perturbation, render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=int(seed))
        replay = actions
        observations, actions, rewards, frames = [obs], [], [], [env.render()]
        terminated = truncated = False
        for t in range(max_steps):
            action = int(replay[t]) if replay is not None else int(greedy_actions(agent, obs[None])[0])
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(float(reward))
            frames.append(env.render())
            if terminated or truncated:
                break
        truncated = truncated or not terminated
    finally:
        env.close()
    episode = Episode(seed=int(seed), observations=np.array(observations, dtype=np.float32),
                      actions=np.array(actions, dtype=np.int64), rewards=np.array(rewards),
                      terminated=bool(terminated), truncated=bool(truncated))
    return episode, frames


def kept_frames(frames: Sequence[np.ndarray], every: int) -> list[np.ndarray]:
    """Every ``every``-th frame, and the last one (so the animation ends where the episode ends)."""
    picked = list(frames[::every])
    if len(frames) and (len(frames) - 1) % every:
        picked.append(frames[-1])
    return picked


def encode_gif(frames: Sequence[np.ndarray], every: int = 2, scale: float = 0.5) -> bytes:
    """An endlessly looping GIF of :func:`kept_frames`, shrunk by ``scale``, played in real time."""
    from PIL import Image
    import imageio.v3 as iio

    if every < 1 or not 0 < scale <= 1:
        raise ValueError(f"need every >= 1 and 0 < scale <= 1, got every={every}, scale={scale}")
    picked = kept_frames(frames, every)
    if not picked:
        raise ValueError("no frames to encode")
    h, w = picked[0].shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = [np.asarray(Image.fromarray(f).resize(size, Image.LANCZOS)) for f in picked]
    duration = 1000 * every / FPS        # milliseconds per kept frame: real time
    return iio.imwrite("<bytes>", small, extension=".gif", duration=duration, loop=0)


def record(agent: Agent | None, seed: int, out: str | os.PathLike,
           perturbation: Perturbation | Mapping | None = None, max_bytes: int = MAX_BYTES, scale: float = 0.5,
           actions: Sequence[int] | None = None) -> Recording:
    """Fly ``agent`` greedily on ``seed`` (or replay ``actions``, see :func:`fly_and_render`) and
    save the episode as a GIF at ``out``, below ``max_bytes``."""
    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise ValueError(f"the recording is an animated GIF: give a path ending in .gif, not {out.name!r}")
    episode, frames = fly_and_render(agent, seed, perturbation, actions=actions)
    every = 2
    while True:
        data = encode_gif(frames, every=every, scale=scale)
        if len(data) <= max_bytes:
            break
        if every >= 16:
            raise ValueError(f"seed {seed}: even one frame in {every} makes a {len(data)}-byte GIF, "
                             f"over the {max_bytes}-byte limit; record at a smaller scale")
        every *= 2
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    return Recording(path=out, episode=episode, frames_kept=len(kept_frames(frames, every)),
                     size_bytes=len(data))


def scored_landing(agent: Agent | None, fingerprint: str, seed: int, seeds: Sequence[int], name: str = "agent",
                   fly: Callable[[Sequence[int]], Sequence] | None = None) -> dict:
    """The GIF of the episode on ``seed`` exactly as an evaluation over ``seeds`` flew it (all
    seeds in lockstep, as :func:`lunarlab.evaluate.evaluate` does; or ``fly(seeds)``, which
    returns the episodes, for an agent the plain rollout cannot fly, such as a planner),
    cached by the agent's ``fingerprint`` and the seeds. Returns ``{"gif": bytes, "seed",
    "ret", "outcome", "steps", "caption"}``."""
    import tempfile

    import torch

    from .artifacts import cached

    seeds = [int(s) for s in seeds]
    if int(seed) not in seeds:
        raise ValueError(f"seed {seed} is not among the {len(seeds)} evaluation seeds given")

    def build(_) -> dict:
        flown = fly(seeds) if fly is not None else run_episodes(agent, seeds)
        episode = {e.seed: e for e in flown}[int(seed)]
        with tempfile.TemporaryDirectory() as folder:
            rec = record(None, seed, Path(folder) / "landing.gif", actions=episode.actions)
            data = rec.path.read_bytes()
        return {"gif": torch.frombuffer(bytearray(data), dtype=torch.uint8), "ret": rec.ret,
                "outcome": rec.outcome, "steps": len(rec.episode)}

    key = {"agent": fingerprint, "seed": int(seed), "seeds": seeds}
    stored = cached(f"landing-{name.replace(' ', '_')}", key, build)
    gif = stored["gif"].numpy().tobytes()
    return {"gif": gif, "seed": int(seed), "ret": stored["ret"], "outcome": stored["outcome"],
            "steps": stored["steps"], "caption": caption(name, seed, stored["ret"], stored["outcome"], stored["steps"])}
