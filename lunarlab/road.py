"""The toy road: compounding error in a world small enough to see (numpy only).

A point robot drives along a winding road (a sine-wave centerline) at a fixed
forward speed. Each step it chooses a lateral move ``u`` (clipped), and
actuation noise is added. An expert steers toward the centerline a little
ahead; a learner fits the expert's moves with ridge regression on narrow
radial-basis features, so it is only reliable near states it has seen. Leaving
the road means a lateral deviation above ``half_width`` from the centerline.

The experiment (:func:`run_experiment`) clones the expert from clean
demonstrations (behavioral cloning), runs DAgger for a few rounds, and deploys
BC, DAgger and the expert with ordinary noise. All random draws come from one
generator, in a fixed order, so a seed gives the same numbers every time.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

Policy = Callable[[float, float], float]


@dataclasses.dataclass(frozen=True)
class RoadConfig:
    amplitude: float = 1.0      # centerline y = amplitude * sin(frequency * x)
    frequency: float = 0.9
    dx: float = 0.10            # forward distance per step
    horizon: int = 200          # steps per rollout (T)
    clip: float = 0.15          # largest lateral move per step
    half_width: float = 0.5     # off the road beyond this deviation
    demo_episodes: int = 20
    demo_noise: float = 0.004
    demo_spread: float = 0.01   # std of the starting lateral offset
    test_episodes: int = 50
    test_noise: float = 0.02
    test_spread: float = 0.05
    dagger_rounds: int = 4
    dagger_episodes: int = 10   # learner rollouts per DAgger round
    ridge: float = 1e-3
    width_x: float = 1.2        # RBF widths
    width_y: float = 0.12

    def __post_init__(self):
        if self.horizon < 1:
            raise ValueError(f"horizon must be a positive number of steps, got {self.horizon}")
        for name in ("demo_episodes", "test_episodes", "dagger_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.dagger_rounds < 0:
            raise ValueError(f"dagger_rounds must be >= 0, got {self.dagger_rounds}")


class Road:
    """The road world for one config: centerline, expert, rollouts, learner."""

    def __init__(self, config: RoadConfig = RoadConfig()):
        self.config = c = config
        # 24 centers along the 200-step road of the blog, as dense for other horizons
        cx = np.linspace(0, c.horizon * c.dx, max(2, round(24 * c.horizon / 200)))
        cy = np.linspace(-2, 2, 12)
        CX, CY = np.meshgrid(cx, cy)
        self.centers = np.stack([CX.ravel(), CY.ravel()], axis=1)

    def centerline(self, x):
        c = self.config
        return c.amplitude * np.sin(c.frequency * x)

    def expert(self, x: float, y: float) -> float:
        """Steer halfway toward where the centerline will be one step ahead."""
        c = self.config
        return float(np.clip(0.5 * (self.centerline(x + c.dx) - y), -c.clip, c.clip))

    def rollout(self, policy: Policy, episodes: int, noise: float, spread: float,
                rng: np.random.Generator):
        """Run ``episodes`` rollouts. Returns visited states (n, 2), the policy's
        moves (n,), and lateral deviations from the centerline (episodes, T)."""
        c = self.config
        states, moves, deviations = [], [], []
        for _ in range(episodes):
            x, y = 0.0, rng.normal(0.0, spread)
            dev = []
            for _ in range(c.horizon):
                u = policy(x, y)
                states.append((x, y))
                moves.append(u)
                y = y + u + rng.normal(0, noise)
                x = x + c.dx
                dev.append(abs(y - self.centerline(x)))
            deviations.append(dev)
        return np.array(states), np.array(moves), np.array(deviations)

    def features(self, states) -> np.ndarray:
        c = self.config
        s = np.atleast_2d(states)
        return np.exp(-0.5 * (((s[:, None, 0] - self.centers[None, :, 0]) / c.width_x) ** 2
                              + ((s[:, None, 1] - self.centers[None, :, 1]) / c.width_y) ** 2))

    def fit(self, states, moves) -> Policy:
        """Ridge regression of moves on RBF features; returns the fitted policy."""
        c = self.config
        phi = self.features(states)
        w = np.linalg.solve(phi.T @ phi + c.ridge * np.eye(phi.shape[1]), phi.T @ moves)
        return lambda x, y: float(np.clip(self.features([[x, y]])[0] @ w, -c.clip, c.clip))

    def label(self, states) -> np.ndarray:
        """The expert's moves on the given states."""
        return np.array([self.expert(x, y) for x, y in states])

    def off_road(self, deviations) -> np.ndarray:
        """Cumulative share (in %) of rollouts that have left the road by each step."""
        gone = np.maximum.accumulate(deviations > self.config.half_width, axis=1)
        return 100 * gone.mean(axis=0)

    def first_exits(self, deviations) -> np.ndarray:
        """Step index of each rollout's first exit, or -1 if it never left the road."""
        out = deviations > self.config.half_width
        return np.where(out.any(axis=1), out.argmax(axis=1), -1)


def aggregate(S_agg, a_agg, S_new, a_learner, expert_label):
    """DAgger's aggregation step: the states the learner visited (``S_new``) are
    labelled by the expert and appended to the data so far. The learner's own
    moves ``a_learner`` are ignored: they are what DAgger corrects."""
    return np.vstack([S_agg, S_new]), np.concatenate([a_agg, expert_label(S_new)])


@dataclasses.dataclass
class RoadResult:
    config: RoadConfig
    demo_states: np.ndarray
    bc: Policy
    dagger: Policy
    deviations: dict          # name -> (test_episodes, T) lateral deviations
    states: dict              # name -> (test_episodes, T, 2) visited states
    dagger_dataset_size: int

    def off_road(self, name: str) -> np.ndarray:
        return Road(self.config).off_road(self.deviations[name])

    def final_off_road(self, name: str) -> float:
        return float(self.off_road(name)[-1])

    def cost(self, name: str) -> float:
        """Mean number of steps spent off the road per rollout (per-step cost 1 off road)."""
        return float((self.deviations[name] > self.config.half_width).sum(axis=1).mean())

    def summary(self) -> str:
        return (f"off the road by t={self.config.horizon}: BC {self.final_off_road('BC'):.0f}%, "
                f"DAgger {self.final_off_road('DAgger'):.0f}%, expert {self.final_off_road('expert'):.0f}%")


def run_experiment(seed: int = 7, config: RoadConfig = RoadConfig(),
                   aggregate_fn=aggregate) -> RoadResult:
    """Behavioral cloning vs DAgger vs the expert on the road, from one seed.

    ``aggregate_fn`` is DAgger's aggregation step (swappable for the exercise).
    """
    c = config
    road = Road(c)
    rng = np.random.default_rng(seed)
    S_exp, a_exp, _ = road.rollout(road.expert, c.demo_episodes, c.demo_noise, c.demo_spread, rng)
    bc = road.fit(S_exp, a_exp)
    test = lambda policy: road.rollout(policy, c.test_episodes, c.test_noise, c.test_spread, rng)
    S_bc, _, dev_bc = test(bc)
    S_ex, _, dev_ex = test(road.expert)

    learner, S_agg, a_agg = bc, S_exp, a_exp
    for _ in range(c.dagger_rounds):
        S_new, a_new, _ = road.rollout(learner, c.dagger_episodes, c.test_noise, c.test_spread, rng)
        S_agg, a_agg = aggregate_fn(S_agg, a_agg, S_new, a_new, road.label)
        learner = road.fit(S_agg, a_agg)
    S_da, _, dev_da = test(learner)

    shape = (c.test_episodes, c.horizon, 2)
    return RoadResult(
        config=c, demo_states=S_exp, bc=bc, dagger=learner,
        deviations={"BC": dev_bc, "DAgger": dev_da, "expert": dev_ex},
        states={"BC": S_bc.reshape(shape), "DAgger": S_da.reshape(shape), "expert": S_ex.reshape(shape)},
        dagger_dataset_size=len(S_agg),
    )


def horizon_sweep(horizons, seeds, config: RoadConfig = RoadConfig()) -> dict:
    """Run the experiment for each horizon and seed; cost (steps off the road) per
    policy as arrays of shape (len(horizons), len(seeds)), plus BC's disagreement
    with the expert on the expert's deployment states (tolerance = test noise):
    pooled over all steps (``epsilon``) and the largest per-step share
    (``epsilon_max``, the theorem's premise)."""
    costs = {name: np.zeros((len(horizons), len(seeds))) for name in ("BC", "DAgger", "expert")}
    eps = np.zeros((len(horizons), len(seeds)))
    eps_max = np.zeros((len(horizons), len(seeds)))
    for i, T in enumerate(horizons):
        for j, seed in enumerate(seeds):
            result = run_experiment(seed, dataclasses.replace(config, horizon=int(T)))
            for name in costs:
                costs[name][i, j] = result.cost(name)
            per_step = disagreement_per_step(Road(result.config), result.bc,
                                             result.states["expert"], tol=config.test_noise)
            eps[i, j], eps_max[i, j] = per_step.mean(), per_step.max()
    return {"horizons": np.asarray(horizons), "costs": costs, "epsilon": eps,
            "epsilon_max": eps_max}


def load_horizon_sweep(horizons, seeds, config: RoadConfig = RoadConfig()) -> dict:
    """:func:`horizon_sweep` through the artifact cache (:mod:`lunarlab.artifacts`, which
    brings torch in for its file format): it takes about a minute, and ``make test``
    runs the chapter three times."""
    import lunarlab.road as this_module
    from .artifacts import cached

    def build(_) -> dict:
        sweep = horizon_sweep(horizons, seeds, config)
        return {"horizons": sweep["horizons"].tolist(), "costs": {k: v.tolist() for k, v in sweep["costs"].items()},
                "epsilon": sweep["epsilon"].tolist(), "epsilon_max": sweep["epsilon_max"].tolist()}

    key = {"horizons": [int(h) for h in horizons], "seeds": [int(s) for s in seeds],
           "config": dataclasses.asdict(config)}
    stored = cached("road-horizon-sweep", key, build, code=[this_module])
    return {"horizons": np.asarray(stored["horizons"]),
            "costs": {k: np.asarray(v, dtype=float) for k, v in stored["costs"].items()},
            "epsilon": np.asarray(stored["epsilon"], dtype=float),
            "epsilon_max": np.asarray(stored["epsilon_max"], dtype=float)}


def disagreement(road: Road, learner: Policy, states, tol: float) -> float:
    """Share of ``states`` where the learner's move differs from the expert's by more than ``tol``."""
    return float(disagreement_by_state(road, learner, states, tol).mean())


def disagreement_per_step(road: Road, learner: Policy, states, tol: float) -> np.ndarray:
    """For states of shape (episodes, T, 2): the share of episodes, at each step t,
    where the learner's move differs from the expert's by more than ``tol``."""
    states = np.asarray(states)
    flat = disagreement_by_state(road, learner, states.reshape(-1, 2), tol)
    return flat.reshape(states.shape[:2]).mean(axis=0)


def disagreement_by_state(road: Road, learner: Policy, states, tol: float) -> np.ndarray:
    """1.0 where the learner's move differs from the expert's by more than ``tol``, else 0.0."""
    diffs = np.array([abs(learner(x, y) - road.expert(x, y)) for x, y in states])
    return (diffs > tol).astype(float)


def pooled_bound(expert_cost: float, epsilon: float, horizon) -> np.ndarray:
    """The bound that a disagreement rate pooled over all T steps supports:
    J* + epsilon * T^2 (the per-step shares may be uneven; only their mean is known)."""
    T = np.asarray(horizon, dtype=float)
    return expert_cost + np.asarray(epsilon) * T ** 2


def per_step_bound(expert_cost: float, epsilon_max: float, horizon) -> np.ndarray:
    """Ross and Bagnell's bound, for a disagreement rate of at most epsilon_max at
    every step: J* + epsilon_max * T (T + 1) / 2."""
    T = np.asarray(horizon, dtype=float)
    return expert_cost + np.asarray(epsilon_max) * T * (T + 1) / 2
