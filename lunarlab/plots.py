"""One function per figure, one style for all of them.

Every function draws into a new figure and returns it, so a chapter cell is a
single call. Colors follow one palette across the book: each agent keeps its
color from chapter to chapter.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import seaborn as sns

AGENT_COLORS = {
    "expert": "#4c72b0",        # every expert (the road's, the DQN expert): blue
    "BC": "#55a868",
    "DAgger": "#dd8452",
    "heuristic": "#8172b3",
    "random": "#8c8c8c",
    "self-play": "#937860",
    "MCTS": "#da8bc3",
}
ALIASES = {"DQN expert": "expert", "behavioral cloning": "BC"}
NEUTRAL = "#333333"


def set_style() -> None:
    """The book's plotting style (call once per chapter)."""
    sns.set_theme(context="notebook", style="whitegrid", palette="deep")
    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 100, "figure.figsize": (7.5, 4.2),
                         "axes.titleweight": "bold"})


def color(name: str) -> str:
    """The agent's colour, the same in every figure of the book.

    Exact names first (``AGENT_COLORS``, then ``ALIASES``); otherwise the longest
    agent name the label starts with, so "DAgger (seed 2)" or "BC, noisy demos"
    keep their agent's colour. Anything else is drawn in a neutral dark grey.
    """
    name = ALIASES.get(name, name)
    if name in AGENT_COLORS:
        return AGENT_COLORS[name]
    prefixes = [k for k in (*AGENT_COLORS, *ALIASES) if name.startswith(k)]
    if prefixes:
        return color(max(prefixes, key=len))
    return NEUTRAL


def data_gap(hours: Mapping[str, float], highlight: Sequence[str] = ()) -> plt.Figure:
    """Hours of experience per corpus, log scale, as a lollipop chart."""
    names = sorted(hours, key=hours.get)
    values = np.array([hours[n] for n in names])
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    colors = ["#c44e52" if n in highlight else "#7f7f7f" for n in names]
    ax.hlines(range(len(names)), 1, values, color=colors, lw=2.5)
    ax.scatter(values, range(len(names)), color=colors, s=70, zorder=3)
    for i, v in enumerate(values):
        ax.annotate(f"{v:,.0f} h", (v, i), xytext=(8, 0), textcoords="offset points", va="center")
    ax.set_xscale("log")
    ax.set_xlim(1e3, values.max() * 30)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("hours of experience (log scale)")
    ax.set_title("The data gap")
    fig.tight_layout()
    return fig


def reward_parts(totals: Mapping[str, Mapping[str, float]]) -> plt.Figure:
    """Mean reward per episode split into its parts, one group of bars per policy."""
    policies = list(totals)
    parts = list(next(iter(totals.values())))
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(policies)
    x = np.arange(len(parts))
    for i, p in enumerate(policies):
        ax.bar(x + (i - (len(policies) - 1) / 2) * width, [totals[p][k] for k in parts], width,
               label=p, color=color(p))
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(x, parts, rotation=20)
    ax.set_ylabel("mean reward per episode")
    ax.set_title("Where LunarLander's reward comes from")
    ax.legend()
    fig.tight_layout()
    return fig


def episode_trace(parts: Mapping[str, np.ndarray], title: str) -> plt.Figure:
    """Cumulative reward parts over one episode's steps."""
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    for name, values in parts.items():
        ax.plot(np.cumsum(values), label=name)
    ax.plot(np.cumsum(sum(parts.values())), color="black", lw=2.5, label="total")
    ax.set_xlabel("step")
    ax.set_ylabel("cumulative reward")
    ax.set_title(title)
    ax.legend(ncol=2, fontsize="small")
    fig.tight_layout()
    return fig


def road_experiment(result, shown: int = 8) -> plt.Figure:
    """Left: rollouts on the road, first exits marked. Right: cumulative off-road share."""
    from .road import Road

    road = Road(result.config)
    c = result.config
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.6, 1]})
    xs = np.linspace(0, c.horizon * c.dx, 400)
    mid = road.centerline(xs)
    ax.fill_between(xs, mid - c.half_width, mid + c.half_width, color="#76b7b2", alpha=0.25, label="road")
    ax.plot(xs, mid, color="#76b7b2", lw=1)
    for name, style in (("BC", "-"), ("DAgger", "--")):
        states = result.states[name][:shown]
        exits = road.first_exits(result.deviations[name][:shown])
        for k, traj in enumerate(states):
            ax.plot(traj[:, 0], traj[:, 1], style, color=color(name), lw=1.2, alpha=0.85,
                    label=name if k == 0 else None)
            if exits[k] >= 0:
                t = exits[k]
                ax.plot(traj[t, 0] + c.dx, traj[t, 1], "x", color="#c44e52", ms=9, mew=2,
                        label="first exit" if name == "BC" and k == int(np.argmax(exits >= 0)) else None)
    ax.set_xlabel("x (forward)")
    ax.set_ylabel("y (lateral)")
    ax.set_title(f"{shown} rollouts each")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize="small", ncol=4, frameon=False)
    steps = np.arange(1, c.horizon + 1)
    for name, style in (("BC", "-"), ("DAgger", "--"), ("expert", ":")):
        bx.plot(steps, result.off_road(name), style, color=color(name), lw=2.2, label=name)
    bx.set_xlabel("step")
    bx.set_ylabel("rollouts off the road so far (%)")
    bx.set_ylim(-3, 103)
    bx.set_title(f"{c.test_episodes} rollouts per policy")
    bx.legend()
    fig.tight_layout()
    return fig


def horizon_sweep(horizons: Sequence[int], costs: Mapping[str, np.ndarray],
                  bounds: Mapping[str, np.ndarray] | None = None) -> plt.Figure:
    """Measured cost (steps off the road) against horizon T, log-log, with the bounds
    (``bounds[label]``: one value per horizon)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    horizons = np.asarray(horizons)
    for name, values in costs.items():
        values = np.asarray(values)
        mean = values.mean(axis=1)
        ax.errorbar(horizons, np.maximum(mean, 1e-2), yerr=values.std(axis=1), marker="o",
                    capsize=3, color=color(name), label=f"{name} (measured)")
    for (label, values), style in zip((bounds or {}).items(), ("--", "-.", ":")):
        ax.plot(horizons, values, style, color="black", label=label)
    ref = costs["BC"].mean(axis=1)[-1] * (horizons / horizons[-1])
    ax.plot(horizons, ref, ":", color="gray", label="linear growth (reference)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("horizon T (steps)")
    ax.set_ylabel("steps off the road per rollout")
    ax.set_title("Cost against horizon")
    ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapter 3: the DQN expert

def dqn_training_curve(history: Mapping, window: int = 50, solved: float = 200.0) -> plt.Figure:
    """Episode returns over env steps (raw and a moving mean), with the validation scores."""
    steps = np.asarray(history["episode_end_steps"], dtype=float)
    returns = np.asarray(history["episode_returns"], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.scatter(steps, returns, s=3, alpha=0.15, color="#8c8c8c", label="episode return")
    if len(returns) >= window:
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1:], smooth, color=color("DQN expert"), lw=2,
                label=f"mean of the last {window} episodes")
    if history.get("val_steps"):
        vs, vm, vsd = (np.asarray(history[k], dtype=float) for k in ("val_steps", "val_mean", "val_std"))
        ax.errorbar(vs, vm, yerr=vsd, fmt="o", color="black", ms=5, capsize=3,
                    label="validation (greedy, mean $\\pm$ std)")
        if "best_step" in history:
            ax.axvline(history["best_step"], color="black", ls=":", lw=1.5, label="kept checkpoint")
    ax.axhline(solved, color="black", ls="--", lw=1, label=f"solved ({solved:.0f})")
    ax.set_ylim(max(-400, np.percentile(returns, 1) - 20), 330)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title("Learning to land")
    ax.legend(loc="lower right", fontsize=9)
    fig.tight_layout()
    return fig


def _grouped_bars(ax, values: Mapping[str, Sequence[float]], group_names: Sequence[str]) -> None:
    """One group of bars per entry of ``group_names``, one bar per agent in ``values``."""
    width = 0.8 / len(values)
    x = np.arange(len(group_names))
    for i, (name, v) in enumerate(values.items()):
        ax.bar(x + (i - (len(values) - 1) / 2) * width, v, width, label=name, color=color(name))
    ax.set_xticks(x, group_names)


def action_histogram(counts: Mapping[str, Sequence[float]], action_names: Sequence[str]) -> plt.Figure:
    """Share of each action, one group of bars per policy (``counts[policy][action]``)."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    shares = {p: np.asarray(c, dtype=float) / np.sum(c) for p, c in counts.items()}
    _grouped_bars(ax, shares, action_names)
    ax.set_ylabel("share of steps")
    ax.set_title("Which engines the policy fires")
    ax.legend()
    fig.tight_layout()
    return fig


def return_distribution(result, solved: float = 200.0) -> plt.Figure:
    """Histogram of evaluation returns, colored by outcome (landed, crashed, hovered)."""
    palette = {"landed": "#55a868", "crashed": "#c44e52", "hovered": "#dd8452"}
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    returns = np.asarray(result.returns, dtype=float)
    outcomes = np.asarray(result.outcomes)
    bins = np.linspace(min(returns.min(), 0) - 10, max(returns.max(), 300) + 10, 40)
    ax.hist([returns[outcomes == o] for o in palette], bins=bins, stacked=True,
            color=list(palette.values()),
            label=[f"{o} ({int((outcomes == o).sum())})" for o in palette])
    ax.axvline(result.mean, color="black", lw=1.5, label=f"mean {result.mean:.0f}")
    ax.axvline(solved, color="black", ls="--", lw=1, label=f"solved ({solved:.0f})")
    ax.set_xlabel("return")
    ax.set_ylabel("episodes")
    ax.set_title(f"{result.name} on {result.n} held-out seeds")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapters 4-5: imitation

def loss_per_epoch(losses: Sequence[Sequence[float]], title: str = "Cross-entropy per epoch",
                   labels: Sequence[str] | None = None) -> plt.Figure:
    """Training loss per epoch, one curve per fit (per DAgger round)."""
    fig, ax = plt.subplots(figsize=(8, 3.8))
    palette = sns.color_palette("crest", len(losses)) if len(losses) > 1 else [color("BC")]
    for i, curve in enumerate(losses):
        ax.plot(np.arange(1, len(curve) + 1), curve, color=palette[i], lw=1.8,
                label=labels[i] if labels else None)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("cross-entropy (log loss)")
    ax.set_title(title)
    if labels:
        ax.legend(fontsize=8, ncol=min(len(losses), 3))
    fig.tight_layout()
    return fig


def confusion(expert_actions: np.ndarray, student_actions: np.ndarray,
              action_names: Sequence[str], title: str) -> plt.Figure:
    """Where the student's actions agree with the expert's: row-normalised confusion matrix."""
    k = len(action_names)
    m = np.zeros((k, k))
    np.add.at(m, (np.asarray(expert_actions), np.asarray(student_actions)), 1)
    share = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(5.6, 4.4))
    sns.heatmap(share, annot=True, fmt=".0%", cmap="Blues", vmin=0, vmax=1, cbar=False,
                xticklabels=action_names, yticklabels=action_names, ax=ax)
    ax.set_xlabel("student's action")
    ax.set_ylabel("expert's action")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def match_by_gap(edges: Sequence[float], shares: Mapping[str, Sequence[float]]) -> plt.Figure:
    """Action matching per bin of the expert's score gap, one group of bars per bin and
    one bar per student (``shares[student][bin]``, as fractions)."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    _grouped_bars(ax, {name: np.asarray(v) * 100 for name, v in shares.items()},
                  [f"{lo:.2f} to {hi:.2f}" for lo, hi in zip(edges[:-1], edges[1:])])
    ax.axhline(50, color="black", ls=":", lw=1, label="a coin flip between two near-tied actions")
    ax.set_xlabel("expert's best score minus its second best (quarters of the held-out states)")
    ax.set_ylabel("matches the expert (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Where the student matches the expert")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


def per_round(values: Mapping[str, Sequence[float]], ylabel: str, title: str,
              percent: bool = True) -> plt.Figure:
    """One line per quantity across DAgger rounds (round 0 is behavioral cloning)."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for name, v in values.items():
        v = np.asarray(v, dtype=float) * (100 if percent else 1)
        ax.plot(np.arange(len(v)), v, marker="o", lw=2, label=name)
    ax.set_xlabel("DAgger round (0 = behavioral cloning)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return fig


def dagger_rounds(accuracy: Sequence[float], disagreement: Sequence[float]) -> plt.Figure:
    """DAgger's students, one point per student (0 = behavioral cloning). Left: action
    matching on held-out expert states (higher is better). Right: disagreement with the
    expert on the student's own rollout states (lower is better; the last student is
    never flown for labels, so it has no point there)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.6))
    acc = np.asarray(accuracy, dtype=float) * 100
    dis = np.asarray(disagreement, dtype=float) * 100
    ax.plot(np.arange(len(acc)), acc, marker="o", lw=2, color=color("DAgger"))
    ax.set_title("Matches the expert on its states (higher is better)", fontsize=10)
    bx.plot(np.arange(len(dis)), dis, marker="o", lw=2, color=color("DAgger"))
    bx.set_title("Disagrees on its own states (lower is better)", fontsize=10)
    for a, values in ((ax, acc), (bx, dis)):
        a.set_xticks(np.arange(len(acc)))
        a.set_xlim(-0.3, len(acc) - 0.7)
        a.set_xlabel("student of round (0 = behavioral cloning)")
        a.set_ylabel("share of states (%)")
    fig.tight_layout()
    return fig


def over_episode_time(curves: Mapping[str, Mapping[str, np.ndarray]]) -> plt.Figure:
    """Left: disagreement with the expert against time in the episode (episodes still
    flying). Right: share of episodes landed (solid) and crashed (dotted) by each step."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4))
    for name, c in curves.items():
        if "disagreement" in c:
            ax.plot(np.asarray(c["disagreement"]) * 100, color=color(name), lw=1.5, label=name)
        bx.plot(np.asarray(c["landed"]) * 100, color=color(name), lw=2.2, label=f"{name} landed")
        if np.any(c["crashed"]):
            bx.plot(np.asarray(c["crashed"]) * 100, ":", color=color(name), lw=2, label=f"{name} crashed")
    ax.set_xlabel("step within the episode")
    ax.set_ylabel("actions unlike the expert's (%)")
    ax.set_title("Disagreement, among episodes still flying")
    ax.set_ylim(-3, 103)
    bx.set_xlabel("step within the episode")
    bx.set_ylabel("episodes so far (%)")
    bx.set_title("Landings (and crashes) by each step")
    for a in (ax, bx):
        a.legend(fontsize=9)
    fig.tight_layout()
    return fig


def sample_efficiency(n_episodes: Sequence[int], returns: Mapping[str, np.ndarray],
                      expert_mean: float | None = None) -> plt.Figure:
    """Mean evaluation return against expert-labelled episodes; band = min..max over seeds."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, r in returns.items():
        r = np.asarray(r, dtype=float)
        ax.plot(n_episodes, r.mean(axis=1), marker="o", lw=2, color=color(name), label=f"{name} (mean)")
        ax.fill_between(n_episodes, r.min(axis=1), r.max(axis=1), color=color(name), alpha=0.18)
    if expert_mean is not None:
        ax.axhline(expert_mean, color=color("expert"), ls="--", lw=1.2, label="expert")
    ax.set_xscale("log")
    ax.set_xticks(n_episodes, [str(n) for n in n_episodes])
    ax.set_xlabel("expert demonstrations (episodes)")
    ax.set_ylabel("mean return, 100 held-out seeds")
    ax.set_title("Return against demonstrations")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig
