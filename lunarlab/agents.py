"""Every agent of the course by name: how to load it, and what its training cost.

Chapter 8 and the terminal interface (``python -m lunarlab``) need all the
course's agents side by side. Each entry of :data:`AGENTS` says which chapter
built the agent, what it learned from, and how to get it through the artifact
cache (trained once, loaded in seconds afterwards). :func:`load` returns a
:class:`LoadedAgent`: the policy, a fingerprint of its weights (the key of its
cached evaluations) and its :class:`TrainingCost`, read from the training
histories:

* ``env_steps``: environment steps of the agent's own training data
  (exploration, demonstrations, its rollouts), validation flights not counted;
* ``expert_labels``: states labelled by the expert;
* ``simulated_steps``: steps simulated inside a planner's search;
* ``minutes``: CPU minutes of training on this machine, one thread per process (a
  planner's workers included): unlike wall-clock minutes, they do not grow when other
  processes share the cores, as in a build that runs chapters side by side.

An imitation student's cost is its own; the expert it learned from is listed
in ``upstream`` and costs what its own row says.

Agents that later chapters add plug in through a provider module, named in
the entry (``selfplay``: ``lunarlab.selfplay``; ``mcts-dagger`` and
``mcts-net``: ``lunarlab.mcts``). The provider defines::

    def course_agent(name: str, load, progress: bool = True) -> dict:
        start = load("dagger", progress).policy   # an upstream agent, from this registry
        return {"policy": agent,               # observations -> action scores, or None
                "fingerprint": "...",           # changes whenever the agent changes
                "cost": {"env_steps": ..., "expert_labels": ..., "simulated_steps": ..., "minutes": ...},
                "evaluate": fn,                 # optional: fn(seeds, perturbation) -> EvalResult
                "episodes": fn,                 # optional, with evaluate: fn(seeds) -> the nominal episodes
                "max_seeds": 20,                # optional: at most this many seeds per condition, or
                                                # {"nominal": 100, "perturbed": 20}
                "history": {...}}               # optional: the training history

``evaluate`` is for agents that the plain rollout cannot fly (a planner needs
the environment's state, not only the observation); ``max_seeds`` marks an
agent too costly for every seed (the planner uses the first seeds of each
list; a mapping gives one cap for the nominal world and one for perturbed
ones). The provider should not import this module: its source would enter the
cache key of the provider's trained models. It gets the agents it starts from
through ``load`` (this module's :func:`load`), so each agent's recipe is written
once, here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import inspect
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .envs import EVAL_SEEDS, Perturbation
from .evaluate import EvalResult, evaluate
from .rollout import Agent


@dataclasses.dataclass(frozen=True)
class TrainingCost:
    env_steps: int = 0
    expert_labels: int = 0
    simulated_steps: int = 0
    minutes: float = 0.0
    upstream: tuple[str, ...] = ()

    @classmethod
    def from_mapping(cls, values: Mapping) -> "TrainingCost":
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise ValueError(f"unknown training-cost fields {unknown}: allowed are {allowed}")
        return cls(**{k: tuple(v) if k == "upstream" else v for k, v in values.items()})


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    name: str                   # the name on the command line
    label: str                  # the name in tables and figures (and its colour, plots.color)
    chapter: str                # the chapter that builds it
    signal: str                 # what it learned from
    loader: Callable[[bool], "LoadedAgent"] | None = None   # None: comes from ``provider``
    provider: str | None = None  # module that defines course_agent(name, load, progress)

    @property
    def available(self) -> bool:
        """True when the agent can be loaded in this checkout: its provider module exists
        and defines ``course_agent``."""
        if self.loader is not None:
            return True
        if importlib.util.find_spec(self.provider) is None:
            return False
        return callable(getattr(importlib.import_module(self.provider), "course_agent", None))


@dataclasses.dataclass(frozen=True)
class LoadedAgent:
    spec: AgentSpec
    policy: Agent | None
    fingerprint: str
    cost: TrainingCost
    evaluator: Callable[[Sequence[int], Perturbation], EvalResult] | None = None
    flier: Callable[[Sequence[int]], Sequence] | None = None    # seeds -> its nominal episodes (for recordings)
    max_seeds: int | Mapping[str, int] | None = None
    history: Mapping | None = dataclasses.field(default=None, repr=False)   # its training history

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def label(self) -> str:
        return self.spec.label

    def seeds_for(self, seeds: Sequence[int], perturbation: Perturbation | Mapping | None = None) -> tuple[int, ...]:
        """The seeds this agent is scored on in ``perturbation``: all of ``seeds``, or the
        first ``max_seeds`` (its "nominal" or "perturbed" cap when it is a mapping)."""
        seeds = tuple(int(s) for s in seeds)
        cap = self.max_seeds
        if isinstance(cap, Mapping):
            cap = cap["nominal" if Perturbation.from_any(perturbation) == Perturbation() else "perturbed"]
        return seeds if cap is None else seeds[:cap]

    def evaluate(self, seeds: Sequence[int] = EVAL_SEEDS, perturbation: Perturbation | Mapping | None = None,
                 cache: bool = True) -> EvalResult:
        """The evaluation protocol for this agent, cached on disk by fingerprint, seeds and condition."""
        return evaluate_agent(self, seeds, perturbation, cache=cache)


class AgentUnavailable(LookupError):
    """A registered agent whose provider module does not exist (yet) in this checkout."""


# ------------------------------------------------------------ the agents that exist

def _source_fingerprint(*objects) -> str:
    h = hashlib.sha256()
    for obj in objects:
        h.update(inspect.getsource(obj).encode())
    return h.hexdigest()[:16]


def _load_heuristic(progress: bool) -> LoadedAgent:
    from gymnasium.envs.box2d import lunar_lander

    from .rollout import heuristic_policy

    return LoadedAgent(AGENTS["heuristic"], heuristic_policy,
                       _source_fingerprint(heuristic_policy, lunar_lander.heuristic), TrainingCost())


def _load_expert(progress: bool) -> LoadedAgent:
    from .artifacts import fingerprint
    from .dqn import load_expert

    net, history = load_expert(progress=progress)
    cost = TrainingCost(env_steps=int(history["env_steps"]), minutes=history["cpu_seconds"] / 60)
    return LoadedAgent(AGENTS["expert"], net, fingerprint(net), cost, history=history)


# Chapter 4's clone and chapter 5's DAgger student, with the configs those chapters use.
STUDENT_CONFIGS = {
    "bc": ("BC", dict(demo_episodes=20, dagger_iterations=0)),
    "dagger": ("DAgger", dict(demo_episodes=20, dagger_iterations=5, dagger_episodes=10)),
}


def _load_student(name: str) -> Callable[[bool], LoadedAgent]:
    def load(progress: bool) -> LoadedAgent:
        from .artifacts import fingerprint
        from .dqn import load_expert
        from .imitation import ImitationConfig, train_student

        method, kwargs = STUDENT_CONFIGS[name]
        config = ImitationConfig(**kwargs)
        expert, _ = load_expert(progress=progress)
        student, history = train_student(method, expert, config)
        states = history["states"]
        labels = int(states[-1] if isinstance(states, (list, tuple)) else states)
        cost = TrainingCost(env_steps=labels, expert_labels=labels,
                            minutes=history["cpu_seconds"] / 60, upstream=("expert",))
        return LoadedAgent(AGENTS[name], student, fingerprint(student), cost, history=history)
    return load


AGENTS: dict[str, AgentSpec] = {spec.name: spec for spec in (
    AgentSpec("heuristic", "heuristic", "01-mdp", "hand-built rules", loader=_load_heuristic),
    AgentSpec("expert", "expert", "03-dqn-expert", "reward (Double DQN)", loader=_load_expert),
    AgentSpec("bc", "BC", "04-behavioral-cloning", "the expert's demonstrations",
              loader=_load_student("bc")),
    AgentSpec("dagger", "DAgger", "05-dagger", "the expert's labels on the student's own states",
              loader=_load_student("dagger")),
    AgentSpec("selfplay", "self-play", "06-self-play", "its own past versions, from the DAgger student",
              provider="lunarlab.selfplay"),
    AgentSpec("mcts-dagger", "MCTS (DAgger prior)", "07-mcts", "search over a simulator, DAgger as the prior",
              provider="lunarlab.mcts"),
    AgentSpec("mcts-net", "MCTS net", "07-mcts", "its own searches, distilled (no expert labels)",
              provider="lunarlab.mcts"),
)}


def spec(name: str) -> AgentSpec:
    """The registry entry for ``name``; ValueError listing the allowed names otherwise."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}: allowed are {', '.join(AGENTS)}")
    return AGENTS[name]


def available() -> list[str]:
    """The agents this checkout can load, in the course's order."""
    return [name for name, s in AGENTS.items() if s.available]


def load(name: str, progress: bool = True) -> LoadedAgent:
    """Load (or train, through the cache) the agent called ``name``."""
    s = spec(name)
    if s.loader is not None:
        return s.loader(progress)
    if not s.available:
        raise AgentUnavailable(f"agent {name!r} comes from {s.provider}.course_agent, which does not exist "
                               f"in this checkout yet (chapter {s.chapter}); available now: "
                               f"{', '.join(available())}")
    provided = importlib.import_module(s.provider).course_agent(name, load, progress=progress)
    return LoadedAgent(s, provided.get("policy"), str(provided["fingerprint"]),
                       TrainingCost.from_mapping(provided.get("cost", {})),
                       evaluator=provided.get("evaluate"), flier=provided.get("episodes"),
                       max_seeds=provided.get("max_seeds"),
                       history=provided.get("history"))


# ------------------------------------------------------------ cached evaluations

def evaluate_agent(agent: LoadedAgent, seeds: Sequence[int] = EVAL_SEEDS,
                   perturbation: Perturbation | Mapping | None = None, cache: bool = True) -> EvalResult:
    """``agent`` under the evaluation protocol on ``seeds`` (or its first ``max_seeds``), in
    ``perturbation``; the returns and outcomes are cached, keyed by the agent's fingerprint,
    the seeds and the condition (episodes themselves are not kept)."""
    from . import evaluate as evaluate_module
    from .artifacts import cached

    seeds = agent.seeds_for(seeds, perturbation)
    condition = Perturbation.from_any(perturbation)

    def run(_=None) -> EvalResult:
        if agent.evaluator is not None:
            return agent.evaluator(seeds, condition)
        if agent.policy is None:
            raise ValueError(f"agent {agent.name!r} has neither a policy nor an evaluator")
        return evaluate(agent.policy, agent.label, seeds, condition)

    if not cache:
        return run()

    def build(_) -> dict:
        r = run()
        return {"returns": [float(x) for x in r.returns], "outcomes": list(r.outcomes),
                "lengths": [int(x) for x in r.lengths]}

    key = {"agent": agent.fingerprint, "seeds": list(seeds), "perturbation": dataclasses.asdict(condition)}
    stored = cached(f"eval-{agent.name}", key, build, code=[evaluate_module])
    return EvalResult(name=agent.label, seeds=seeds, returns=np.asarray(stored["returns"], dtype=np.float64),
                      outcomes=tuple(stored["outcomes"]), lengths=np.asarray(stored["lengths"]),
                      perturbation=condition)


def evaluate_many(jobs: Iterable[tuple[LoadedAgent, Sequence[int], Perturbation | Mapping | None]]) -> list[EvalResult]:
    """:func:`evaluate_agent` for each ``(agent, seeds, perturbation)``, in order. The jobs of
    agents that the plain rollout flies run two at a time (:func:`lunarlab.workers.parallel_map`);
    an agent with its own evaluator (the planner, which splits its seeds over the cores
    itself) runs in this process. The results are the ones that one by one would give,
    and they are cached the same way."""
    from .workers import parallel_map

    jobs = list(jobs)
    plain = [i for i, (agent, _, _) in enumerate(jobs) if agent.evaluator is None]
    results: dict[int, EvalResult] = dict(zip(plain, parallel_map(lambda i: evaluate_agent(*jobs[i]), plain)))
    return [results[i] if i in results else evaluate_agent(*job) for i, job in enumerate(jobs)]


# ------------------------------------------------------------ the reward table with training costs

COST_COLUMNS = {"env_steps": "env steps", "expert_labels": "expert labels",
                "simulated_steps": "simulated steps", "minutes": "training CPU minutes"}


def comparison_table(loaded: Sequence[LoadedAgent], results: Sequence[EvalResult]):
    """:func:`lunarlab.evaluate.reward_table` of ``results`` (one per agent, same order), with
    each agent's training cost beside it. A student's cost is its own (the expert's is the
    expert's row)."""
    from .evaluate import reward_table

    if len(loaded) != len(results):
        raise ValueError(f"need one result per agent: {len(loaded)} agents, {len(results)} results")
    table = reward_table(results)
    for field, column in COST_COLUMNS.items():
        values = [getattr(a.cost, field) for a in loaded]
        table[column] = [round(v, 1) for v in values] if field == "minutes" else [int(v) for v in values]
    table["trained from"] = [", ".join(AGENTS[u].label for u in a.cost.upstream) or "-" for a in loaded]
    return table
