"""A planner's copy of a LunarLander world: snapshot, restore, and its own noise.

``copy.deepcopy(env)`` does not copy LunarLander: the environment pickles
through EzPickle, which rebuilds a fresh, un-reset environment from its
constructor arguments, so the Box2D world (the lander's position and speed)
is lost. A planner needs its own snapshot.

A :class:`Snapshot` holds everything that decides the next step and that
pybox2d lets us read and write:

* the lander's and both legs' position, angle, linear and angular velocity;
* the legs' ground-contact flags, the game-over flag, the shaping baseline
  (``prev_shaping``), the wind and turbulence indices;
* the step count (LunarLander is cut off after 1000 steps).

Not in it, because pybox2d exposes neither: the contact solver's warm-start
impulses (for leg contacts and for the leg joints) and a body's sleep timer
(a landing is paid when the lander falls asleep). Restoring sets the bodies
awake, which resets that timer. So replays agree closely in free flight and
drift after the first leg contact; :func:`replay_drift` measures it.

Particles are left out: they collide only with the ground, never the lander
(and are only created when rendering).

A :class:`Simulator` is a private environment on the same terrain as a real
episode (reset with the episode's seed and perturbation) whose engine noise
is drawn from its *own* random generator: a planner must not see the real
world's future noise by sharing its RNG state.
"""

from __future__ import annotations

import copy
import math
from typing import Mapping, NamedTuple, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.envs.box2d import lunar_lander as _ll

from .envs import MAX_STEPS, Perturbation, make_env


SOLVER_ITERATIONS = (6 * 30, 2 * 30)   # LunarLander's Box2D velocity and position iterations
SETTLE_STEPS = 30    # the legs swing onto their joint limits after reset: the full solver until then

# LunarLander's constants as Simulator.step uses them, each computed as its step computes it
_SCALE, _DT = _ll.SCALE, 1.0 / _ll.FPS
_MAIN_ENGINE_Y = _ll.MAIN_ENGINE_Y_LOCATION / _ll.SCALE
_HALF_W, _HALF_H = _ll.VIEWPORT_W / _ll.SCALE / 2, _ll.VIEWPORT_H / _ll.SCALE / 2
_LEG_DOWN = _ll.LEG_DOWN / _ll.SCALE


class Snapshot(NamedTuple):
    """The restorable state of one LunarLander episode (see the module docstring)."""

    bodies: tuple        # per body (lander, right leg, left leg): (x, y, angle, vx, vy, omega)
    contacts: tuple      # (right leg on the ground, left leg on the ground)
    game_over: bool
    prev_shaping: float | None
    wind_idx: int | None
    torque_idx: int | None
    steps: int           # steps taken so far in the episode


def _time_limit(env: gym.Env) -> gym.wrappers.TimeLimit | None:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = env.env
    return None


def _steps_of(env: gym.Env) -> int:
    if isinstance(env, Simulator):
        return env.steps
    limit = _time_limit(env)
    return int(limit._elapsed_steps or 0) if limit is not None else 0


def snapshot(env: "gym.Env | Simulator") -> Snapshot:
    """The state of ``env`` (a Gymnasium LunarLander, wrapped or not, or a :class:`Simulator`)."""
    u = env.unwrapped
    if u.lander is None:
        raise ValueError("this environment has not been reset: there is no lander to snapshot")
    bodies = []
    for b in (u.lander, u.legs[0], u.legs[1]):
        x, y = b.position
        vx, vy = b.linearVelocity
        bodies.append((x, y, b.angle, vx, vy, b.angularVelocity))
    return Snapshot(tuple(bodies), (u.legs[0].ground_contact, u.legs[1].ground_contact),
                    u.game_over, u.prev_shaping, getattr(u, "wind_idx", None),
                    getattr(u, "torque_idx", None), _steps_of(env))


def restore(env: "gym.Env | Simulator", snap: Snapshot) -> None:
    """Put ``env`` into the state ``snap`` (taken from an episode on the same terrain)."""
    u = env.unwrapped
    for b, (x, y, angle, vx, vy, omega) in zip((u.lander, u.legs[0], u.legs[1]), snap.bodies):
        b.transform = ((x, y), angle)
        b.linearVelocity = (vx, vy)
        b.angularVelocity = omega
        b.awake = True
    u.legs[0].ground_contact, u.legs[1].ground_contact = snap.contacts
    u.game_over = snap.game_over
    u.prev_shaping = snap.prev_shaping
    if snap.wind_idx is not None:
        u.wind_idx, u.torque_idx = snap.wind_idx, snap.torque_idx
    if isinstance(env, Simulator):
        env.steps = snap.steps
    else:
        limit = _time_limit(env)
        if limit is not None:
            limit._elapsed_steps = snap.steps


class Simulator:
    """A private LunarLander on the terrain of episode ``seed``, with its own engine noise.

    ``Simulator(seed, perturbation, rng)`` resets a new environment with the
    episode's seed (same terrain, helipad and physics), then replaces its
    random generator by ``rng`` (a ``np.random.Generator`` or a seed). Use
    :meth:`restore` to jump to a real state, :meth:`step` to look ahead.

    ``iterations``: Box2D's (velocity, position) solver iterations per step.
    LunarLander uses (180, 60), and they cost most of a step's time; a planner
    may trade some accuracy for speed with fewer. They are used only in free
    flight: for the first ``SETTLE_STEPS`` steps (the legs swing onto their
    joint limits) and whenever a body is near the ground (it has a contact
    candidate) the full solver runs. :func:`replay_drift` measures the cost.
    """

    def __init__(self, seed: int, perturbation: Perturbation | Mapping | None = None,
                 rng: np.random.Generator | int = 0, iterations: tuple[int, int] = SOLVER_ITERATIONS):
        if len(iterations) != 2 or min(int(i) for i in iterations) < 1:
            raise ValueError(f"iterations are (velocity, position) solver iterations >= 1, got {iterations}")
        self.iterations = (int(iterations[0]), int(iterations[1]))
        self.env = make_env(perturbation).unwrapped
        self.env.reset(seed=int(seed))
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.env.np_random = self.rng       # the copies' own noise, never the real env's
        self.steps = 0          # the episode's step count (a restore sets it)
        self.simulated = 0      # steps this simulator has taken in all (what a planner's lookahead cost)

    @property
    def unwrapped(self):
        return self.env

    def snapshot(self) -> Snapshot:
        return snapshot(self)

    def restore(self, snap: Snapshot) -> None:
        restore(self, snap)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool]:
        """One step: ``(observation, reward, terminated, truncated)``; truncated at 1000 steps.

        The same physics as Gymnasium's ``LunarLander.step`` (discrete actions, no
        rendering), written without its per-step checks and numpy scalar work, so
        that a planner's lookahead runs several times faster. It computes every
        number with the same operations in the same order: from the same reset and
        the same noise it flies a whole landing exactly as Gymnasium's step does,
        bit for bit (a test holds it to that).
        """
        u, action = self.env, int(action)
        if not 0 <= action < 4:
            raise ValueError(f"action must be 0, 1, 2 or 3, got {action}")
        lander, legs = u.lander, u.legs
        if u.enable_wind and not (legs[0].ground_contact or legs[1].ground_contact):
            k = u.wind_idx
            lander.ApplyForceToCenter((math.tanh(math.sin(0.02 * k) + math.sin(math.pi * 0.01 * k))
                                       * u.wind_power, 0.0), True)
            u.wind_idx = k + 1
            k = u.torque_idx
            lander.ApplyTorque(math.tanh(math.sin(0.02 * k) + math.sin(math.pi * 0.01 * k))
                               * u.turbulence_power, True)
            u.torque_idx = k + 1
        angle = lander.angle
        tip = (math.sin(angle), math.cos(angle))
        side = (-tip[1], tip[0])
        r0, r1 = self.rng.random(2).tolist()            # the engine's dispersion
        d0, d1 = (-1.0 + 2.0 * r0) / _SCALE, (-1.0 + 2.0 * r1) / _SCALE
        pos = lander.position
        px, py = pos.x, pos.y
        m_power = s_power = 0.0
        if action == 2:
            m_power = 1.0
            ox = tip[0] * (_MAIN_ENGINE_Y + 2 * d0) + side[0] * d1
            oy = -tip[1] * (_MAIN_ENGINE_Y + 2 * d0) - side[1] * d1
            lander.ApplyLinearImpulse((-ox * _ll.MAIN_ENGINE_POWER, -oy * _ll.MAIN_ENGINE_POWER),
                                      (px + ox, py + oy), True)
        elif action != 0:
            s_power, direction = 1.0, action - 2
            away = 3 * d1 + direction * _ll.SIDE_ENGINE_AWAY / _SCALE
            ox = tip[0] * d0 + side[0] * away
            oy = -tip[1] * d0 - side[1] * away
            at = (px + ox - tip[0] * 17 / _SCALE, py + oy + tip[1] * _ll.SIDE_ENGINE_HEIGHT / _SCALE)
            lander.ApplyLinearImpulse((-ox * _ll.SIDE_ENGINE_POWER, -oy * _ll.SIDE_ENGINE_POWER), at, True)
        if (self.iterations == SOLVER_ITERATIONS or self.steps < SETTLE_STEPS
                or legs[0].contacts or legs[1].contacts or lander.contacts):
            u.world.Step(_DT, *SOLVER_ITERATIONS)   # legs settling, or near the ground
        else:
            u.world.Step(_DT, *self.iterations)
        pos, vel = lander.position, lander.linearVelocity
        w, h = _HALF_W, _HALF_H
        state = [(pos.x - w) / w, (pos.y - (u.helipad_y + _LEG_DOWN)) / h,
                 vel.x * w / _ll.FPS, vel.y * h / _ll.FPS, lander.angle,
                 20.0 * lander.angularVelocity / _ll.FPS,
                 1.0 if legs[0].ground_contact else 0.0, 1.0 if legs[1].ground_contact else 0.0]
        shaping = (-100 * math.sqrt(state[0] * state[0] + state[1] * state[1])
                   - 100 * math.sqrt(state[2] * state[2] + state[3] * state[3])
                   - 100 * abs(state[4]) + 10 * state[6] + 10 * state[7])
        reward = shaping - u.prev_shaping if u.prev_shaping is not None else 0.0
        u.prev_shaping = shaping
        reward -= m_power * 0.30 + s_power * 0.03
        terminated = False
        if u.game_over or abs(state[0]) >= 1.0:
            terminated, reward = True, -100.0
        if not lander.awake:
            terminated, reward = True, 100.0
        self.steps += 1
        self.simulated += 1
        return (np.array(state, dtype=np.float32), float(reward), terminated,
                (not terminated) and self.steps >= MAX_STEPS)

    def close(self) -> None:
        self.env.close()


# ------------------------------------------------------------ measurements

def replay_drift(seed: int, actions: Sequence[int], perturbation: Perturbation | Mapping | None = None,
                 start: int = 0, iterations: tuple[int, int] = SOLVER_ITERATIONS) -> dict:
    """Fly ``actions`` in a real episode, restore a copy at step ``start``, replay the rest.

    The copy's engine noise is made equal to the real run's (its generator is
    set to the real one's state at ``start``), so any difference is the
    snapshot's, not the noise's. Returns the per-step maximum absolute
    observation difference while both fly (index 0 is step ``start + 1``), the
    step of the first leg contact in the real run (or None), and each run's end
    step and final reward (the copy flies on with engines off after the
    recorded actions, for at most 50 steps past the real end; None if it is
    still flying then).
    """
    real = make_env(perturbation)
    obs, _ = real.reset(seed=int(seed))
    real_obs, ends = [], {}
    actions = [int(a) for a in actions]
    for t, a in enumerate(actions[:start]):
        obs, _, term, trunc, _ = real.step(a)
        if term or trunc:
            raise ValueError(f"the episode ends at step {t + 1}, before start={start}")
    snap = snapshot(real)
    copy_rng = copy.deepcopy(real.unwrapped.np_random)
    sim = Simulator(seed, perturbation, rng=copy_rng, iterations=iterations)
    sim.restore(snap)
    diffs, contact, end_real, end_copy = [], None, None, None
    last = {}
    for t in range(start + 1, MAX_STEPS + 1):
        a = actions[t - 1] if t - 1 < len(actions) else 0   # past the recorded actions: engines off
        if end_real is None:
            o_real, r_real, term, trunc, _ = real.step(a)
            if contact is None and (o_real[6] or o_real[7]):
                contact = t
            if term or trunc:
                end_real, last["real"] = t, float(r_real)
        if end_copy is None:
            o_copy, r_copy, term_c, trunc_c = sim.step(a)
            if term_c or trunc_c:
                end_copy, last["copy"] = t, float(r_copy)
        if end_real is None and end_copy is None:
            diffs.append(float(np.max(np.abs(o_real - o_copy))))
        if end_real is not None and (end_copy is not None or t - end_real >= 50):
            break
    real.close()
    sim.close()
    return {"diff": np.array(diffs), "first_contact": contact, "end_real": end_real,
            "end_copy": end_copy, "final_real": last.get("real"), "final_copy": last.get("copy")}


def deepcopy_fails(seed: int = 0) -> str:
    """What happens when a reset LunarLander is deep-copied and stepped: the error's message."""
    env = make_env()
    env.reset(seed=int(seed))
    clone = copy.deepcopy(env)
    try:
        clone.step(0)
    except Exception as err:  # the copy was rebuilt from constructor arguments, never reset
        return f"{type(err).__name__}: {err}"
    finally:
        env.close()
    return ""


def hover_policy(obs: np.ndarray, height: float = 0.7) -> np.ndarray:
    """A hand-written controller that holds the lander near ``height`` above the pad
    (Gymnasium's heuristic with a fixed hover target), as one-hot action scores:
    free flight with no leg contact, for as long as one likes."""
    obs = np.asarray(obs, dtype=np.float64)
    out = np.zeros((len(obs), 4), dtype=np.float32)
    for i, s in enumerate(obs):
        angle_targ = np.clip(s[0] * 0.5 + s[2] * 1.0, -0.4, 0.4)
        angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0
        hover_todo = (height - s[1]) * 0.5 - s[3] * 0.5
        a = 0
        if hover_todo > abs(angle_todo) and hover_todo > 0.05:
            a = 2
        elif angle_todo < -0.05:
            a = 3
        elif angle_todo > 0.05:
            a = 1
        out[i, a] = 1.0
    return out
