"""One function per figure, one style for all of them.

Every function draws into a new figure and returns it, so a chapter cell is a
single call. Colors follow one palette across the book: each agent keeps its
color from chapter to chapter.
"""

from __future__ import annotations

import itertools
import textwrap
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
    "MCTS net": "#64b5cd",
}
ALIASES = {"DQN expert": "expert", "behavioral cloning": "BC"}
NEUTRAL = "#333333"
# colours for what is not an agent (outcomes, reward parts, copies of the world, rounds,
# differences): none of them is an agent's colour
OTHER_COLORS = ("#222222", "#c44e52", "#3b9a93", "#c9a227", "#777777", "#8b1e3f")
OUTCOME_COLORS = {"crashed": OTHER_COLORS[1], "hovered": OTHER_COLORS[3]}
# league members by index (0: the start), a fixed ramp, so a member keeps its colour in every figure
MEMBER_COLORS = [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in
                 (np.array(sns.color_palette("crest", 10)) * 255).round().astype(int)]


def wrapped(names: Sequence[str], width: int = 9) -> list[str]:
    """Tick labels broken over lines, so that long agent names do not run into each other."""
    return [textwrap.fill(n, width) for n in names]


def same_as(series: Mapping[str, Sequence], rtol: float = 0.0) -> dict[str, str]:
    """For each label whose data equal an earlier label's (exactly, or within ``rtol``),
    that earlier label: its line would be drawn under the later one and vanish, so the
    figure says so. An exact twin is named first; otherwise the first earlier label,
    not itself a twin, that the data are close to."""
    seen: dict[str, np.ndarray] = {}
    twins = {}
    for label, data in series.items():
        data = np.asarray(data, dtype=float)
        same = [k for k, v in seen.items() if v.shape == data.shape]
        twin = next((k for k in same if np.array_equal(seen[k], data)), None)
        if twin is None and rtol > 0:
            twin = next((k for k in same if k not in twins and np.allclose(seen[k], data, rtol=rtol, atol=0)),
                        None)
        if twin is not None:
            twins[label] = twin
        seen[label] = data
    return twins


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
    styles = ["-", "--", "-.", ":"]
    colors = OTHER_COLORS[1:]          # reward parts are not agents; black is the total
    for i, (name, values) in enumerate(parts.items()):
        total = np.cumsum(values)
        flat = np.max(np.abs(total)) < 1      # on the zero line with the other flat parts: say so
        ax.plot(total, ls=styles[i % len(styles)], lw=1.8, color=colors[i % len(colors)],
                label=name + (" (stays near 0)" if flat else ""))
    ax.plot(np.cumsum(sum(parts.values())), color="black", lw=2.5, label="total")
    ax.set_xlabel("step")
    ax.set_ylabel("cumulative reward")
    ax.set_title(title)
    ax.legend(ncol=2, fontsize="small")
    fig.tight_layout()
    return fig


def contact_flags(record, title: str) -> plt.Figure:
    """One flight's legs, one row each (``record``: :func:`lunarlab.contacts.replay_contacts`):
    shaded where the physics has the leg on the ground, the observation's flag as a line,
    and marks where the flag reads 0 on the ground. The steps start shortly before touchdown."""
    down = record[record["pieces"] > 0]
    first = int(down["step"].min()) - 10 if len(down) else 0
    legs = list(dict.fromkeys(record["leg"]))
    fig, axes = plt.subplots(len(legs), 1, figsize=(7.5, 1.6 + 1.2 * len(legs)), sharex=True, squeeze=False)
    for ax, leg in zip(axes[:, 0], legs):
        r = record[(record["leg"] == leg) & (record["step"] >= first)]
        touching = (r["pieces"] > 0).to_numpy()
        ax.fill_between(r["step"], 0, touching, step="mid", color="#76b7b2", alpha=0.35,
                        label="leg on the ground (physics)")
        ax.step(r["step"], r["flag"].astype(float), where="mid", color=NEUTRAL, lw=1.5,
                label="flag in the observation")
        wrong = r[r["wrong"]]
        ax.plot(wrong["step"], np.full(len(wrong), 0.5), "|", color="#c44e52", ms=8,
                label="flag wrong")
        ax.set_yticks([0, 1])
        ax.set_ylim(-0.15, 1.15)
        ax.set_ylabel(f"{leg} leg")
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("step")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize="small",
               frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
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
    fig, ax = plt.subplots(figsize=(7, 5))
    horizons = np.asarray(horizons)
    for name, values in costs.items():
        values = np.asarray(values)
        mean = values.mean(axis=1)
        floor = " (measured; 0 drawn at 0.01)" if np.any(mean < 1e-2) else " (measured)"
        ax.errorbar(horizons, np.maximum(mean, 1e-2), yerr=values.std(axis=1), marker="o",
                    capsize=3, color=color(name), label=name + floor)
    for (label, values), style in zip((bounds or {}).items(), ("--", "-.", ":")):
        ax.plot(horizons, values, style, color="black", label=label)
    ref = costs["BC"].mean(axis=1)[-1] * (horizons / horizons[-1])
    ax.plot(horizons, ref, ":", color="gray", label="linear growth (reference)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(horizons, [str(int(h)) for h in horizons])
    ax.minorticks_off()
    if any(np.any(np.asarray(v).mean(axis=1) < 1e-2) for v in costs.values()):   # the floor's tick reads 0
        lo, hi = ax.get_ylim()
        ticks = [t for t in ax.get_yticks() if 1e-2 < t <= hi]
        ax.set_yticks([1e-2, *ticks], ["0", *[f"$10^{{{np.log10(t):.0f}}}$" for t in ticks]])
        ax.set_ylim(lo, hi)
    ax.set_xlabel("horizon T (steps)")
    ax.set_ylabel("steps off the road per rollout")
    ax.set_title("Cost against horizon")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2,
              frameon=False)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapter 3: the DQN expert

def dqn_training_curve(history: Mapping, window: int = 50, solved: float = 200.0) -> plt.Figure:
    """Episode returns over env steps (raw and a moving mean), with the validation scores."""
    steps = np.asarray(history["episode_end_steps"], dtype=float)
    returns = np.asarray(history["episode_returns"], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4.2))
    steps = steps / 1e6
    ax.scatter(steps, returns, s=3, alpha=0.15, color="#8c8c8c", label="episode return")
    if len(returns) >= window:
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1:], smooth, color=color("DQN expert"), lw=2,
                label=f"mean of the last {window} episodes")
    if history.get("val_steps"):
        vs, vm, vsd = (np.asarray(history[k], dtype=float) for k in ("val_steps", "val_mean", "val_std"))
        vs = vs / 1e6
        ax.errorbar(vs, vm, yerr=vsd, fmt="o", color="black", ms=5, capsize=3,
                    label="validation (greedy, mean $\\pm$ std)")
        if "best_step" in history:
            ax.axvline(history["best_step"] / 1e6, color="black", ls=":", lw=1.5, label="kept checkpoint")
    ax.axhline(solved, color="black", ls="--", lw=1, label=f"solved ({solved:.0f})")
    top = 330 if not history.get("val_steps") else max(330, float((vm + vsd).max()) + 10)
    bottom = max(-400, np.percentile(returns, 1) - 20)
    hidden = int((returns < bottom).sum())
    ax.set_ylim(bottom, top)
    if hidden:
        ax.text(0.01, 0.02, f"{hidden} episodes below {bottom:.0f} not shown", transform=ax.transAxes,
                fontsize=8, color="#666666")
    ax.set_xlabel("environment steps (millions)")
    ax.set_ylabel("return")
    ax.set_title("Learning to land")
    # below the axes, off the data; the faint dots' entry drawn solid and larger
    legend = ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=3, fontsize=9, frameon=False)
    dots = legend.legend_handles[0]
    dots.set_alpha(1)
    dots.set_sizes([25])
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
    palette = {"landed": color(result.name), **OUTCOME_COLORS}     # landings in the agent's colour
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    returns = np.asarray(result.returns, dtype=float)
    outcomes = np.asarray(result.outcomes)
    lo, hi = min(returns.min(), solved), max(returns.max(), solved)     # the data, and the solved line
    pad = 0.03 * (hi - lo) if hi > lo else 10.0
    bins = np.linspace(lo - pad, hi + pad, 40)
    ax.hist([returns[outcomes == o] for o in palette], bins=bins, stacked=True,
            color=list(palette.values()),
            label=[f"{o} ({int((outcomes == o).sum())})" for o in palette])
    ax.axvline(result.mean, color="black", lw=1.5, label=f"mean {result.mean:.0f}")
    ax.axvline(solved, color="black", ls="--", lw=1, label=f"solved ({solved:.0f})")
    ax.set_xlabel("return")
    ax.set_ylabel("episodes")
    ax.yaxis.set_major_locator(plt.MaxNLocator(integer=True))
    ax.set_title(f"{result.name} on {result.n} held-out seeds")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapters 4-5: imitation

def loss_per_epoch(losses: Sequence[Sequence[float]], title: str = "Cross-entropy per epoch",
                   labels: Sequence[str] | None = None) -> plt.Figure:
    """Training loss per epoch, one curve per fit (per DAgger round)."""
    fig, ax = plt.subplots(figsize=(8, 3.8))
    # the first fit is behavioral cloning (its colour), the later rounds DAgger's colour, darker each round
    later = len(losses) - 1
    palette = [color("BC")] + (sns.dark_palette(color("DAgger"), later + 2, reverse=True)[:later] if later else [])
    for i, curve in enumerate(losses):
        ax.plot(np.arange(1, len(curve) + 1), curve, color=palette[i], lw=1.8,
                label=labels[i] if labels else None)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("cross-entropy (log loss)")
    ax.set_title(title)
    if labels:
        ax.legend(fontsize=9, ncol=min(len(losses), 3), handlelength=3)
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
                xticklabels=[n.replace(" ", "\n") for n in action_names], yticklabels=action_names, ax=ax)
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
    ax.legend(fontsize=9, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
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
    ax.set_title("Matches the expert on held-out expert states (higher is better)", fontsize=10)
    bx.plot(np.arange(len(dis)), dis, marker="o", lw=2, color=color("DAgger"))
    bx.set_title("Disagrees on its own states (lower is better)", fontsize=10)
    # the same span of percentage points in both panels, so that equal moves look equal
    span = max(np.ptp(acc), np.ptp(dis)) + 4
    for a, values in ((ax, acc), (bx, dis)):
        a.set_xticks(np.arange(len(acc)))
        a.set_xlim(-0.3, len(acc) - 0.7)
        mid = (values.min() + values.max()) / 2
        a.set_ylim(mid - span / 2, mid + span / 2)
        a.set_xlabel("student of round (0 = behavioral cloning)")
        a.set_ylabel("share of states (%)")
    if len(dis) < len(acc):
        bx.annotate("never flown\nfor labels", (len(acc) - 1, bx.get_ylim()[0]), xytext=(8, 4),
                    textcoords="offset points", ha="right", va="bottom", fontsize=9, color="#666666")
    fig.tight_layout()
    return fig


def over_episode_time(curves: Mapping[str, Mapping[str, np.ndarray]]) -> plt.Figure:
    """Left: disagreement with the expert against time in the episode (episodes still
    flying). Right: share of episodes landed and crashed (dotted) by each step, over the steps
    where they happen."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4))
    styles = ["-", "--", "-."]                    # curves that coincide stay visible
    crashes = False
    for i, (name, c) in enumerate(curves.items()):
        if "disagreement" in c:
            ax.plot(np.asarray(c["disagreement"]) * 100, color=color(name), lw=1.5, label=name)
        landed = np.asarray(c["landed"]) * 100
        bx.plot(landed, styles[i % len(styles)], color=color(name), lw=2.2,
                label=f"{name} landed ({landed[-1]:.0f}% in all)")
        if np.any(c["crashed"]):
            crashes = True
            bx.plot(np.asarray(c["crashed"]) * 100, ":", color=color(name), lw=2, label=f"{name} crashed")
    # from a little before the first landing to a little after the last one
    moving = np.concatenate([np.flatnonzero(np.diff(np.asarray(c[k]))) for c in curves.values()
                             for k in ("landed", "crashed")])
    if len(moving):
        bx.set_xlim(max(0, moving.min() - 30), moving.max() + 30)
    ax.set_xlabel("step within the episode")
    ax.set_ylabel("actions unlike the expert's (%)")
    ax.set_title("Disagreement, among episodes still flying")
    ax.set_ylim(-3, 103)
    bx.set_xlabel("step within the episode")
    bx.set_ylabel("episodes so far (%)")
    bx.set_title("Landings and crashes by each step" if crashes else "Landings by each step")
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
        ax.fill_between(n_episodes, r.min(axis=1), r.max(axis=1), color=color(name), alpha=0.18,
                        label=f"{name} (lowest to highest of {r.shape[1]} repeats)")
    if expert_mean is not None:
        ax.axhline(expert_mean, color=color("expert"), ls="--", lw=1.2, label=f"expert ({expert_mean:.0f})")
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, max(hi, expert_mean + 0.06 * (hi - lo)))     # the line off the top spine
    ax.set_xscale("log")
    ax.set_xticks(n_episodes, [str(n) for n in n_episodes])
    ax.set_xlabel("expert demonstrations (episodes)")
    ax.set_ylabel("mean return, 100 held-out seeds")
    ax.set_title("Return against demonstrations")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapter 6: self-play

def selfplay_generations(history: Mapping, title: str = "Evaluation reward across generations") -> plt.Figure:
    """Per generation: mean return on the gate's paired development episodes (training
    conditions) and on the nominal validation seeds; rejected candidates hollow."""
    gens = np.asarray(history["generation"])
    accepted = np.asarray(history["accepted"], dtype=bool)
    fig, ax = plt.subplots(figsize=(7.5, 4))
    for key, label, style in (("gate_mean", "gate episodes (training conditions)", "-"),
                              ("validation_mean", "validation seeds (nominal)", "--")):
        values = np.asarray(history[key], dtype=float)
        ax.plot(gens, values, style, color=color("self-play"), lw=1.6, label=label)
        ax.scatter(gens[accepted], values[accepted], color=color("self-play"), zorder=3, s=40)
        ax.scatter(gens[~accepted], values[~accepted], facecolor="white", edgecolor=color("self-play"),
                   zorder=3, s=40)
    ax.set_xticks(gens)
    ax.set_xlabel("generation (filled: joined the league, hollow: rejected by the gate)" if (~accepted).any()
                  else "generation")
    ax.set_ylabel("mean return")
    ax.set_title(title)
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


def selfplay_losses(history: Mapping, terms: Sequence[str]) -> plt.Figure:
    """Each term of the multi-objective loss over training, one panel per term
    (their scales differ by orders of magnitude)."""
    steps = np.asarray(history["loss_steps"]) / 1000
    cols = min(len(terms), 3)
    rows = -(-len(terms) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.75 * rows), squeeze=False)
    for ax, term in zip(axes.flat, terms):
        ax.plot(steps, history[f"loss {term}"], color=color("self-play"), lw=1.2)
        ax.set_title(term, fontsize=11)
    for ax in axes.flat[len(terms):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("loss")
    fig.supxlabel("env steps (thousands)", fontsize=11)
    fig.suptitle("Self-play training loss over time, by term", fontweight="bold")
    fig.tight_layout()
    return fig


def win_rate_heatmap(matrix: np.ndarray, labels: Sequence[str]) -> plt.Figure:
    """The league's win-rate matrix: share of paired episodes the row member wins against the column."""
    k = len(labels)
    if k < 2:       # nobody to play: a note, not a single masked cell
        fig, ax = plt.subplots(figsize=(5.0, 1.2))
        ax.text(0.5, 0.5, f"a league of one ({labels[0] if k else 'empty'}): no matches to show",
                ha="center", va="center", fontsize=11, color="#555555", transform=ax.transAxes)
        ax.axis("off")
        return fig
    fig, ax = plt.subplots(figsize=(max(1.0 * k + 2.5, 6.0), 0.8 * k + 1.8))
    self_match = np.eye(k, dtype=bool)      # a member does not play itself: no colour, a dash
    sns.heatmap(np.asarray(matrix) * 100, mask=self_match, annot=True, fmt=".0f", cmap="vlag", center=50,
                vmin=0, vmax=100, xticklabels=labels, yticklabels=labels, cbar_kws={"label": "row wins (%)"},
                ax=ax)
    ax.set_facecolor("#f2f2f2")
    ax.grid(False)
    for i in range(k):
        ax.text(i + 0.5, i + 0.5, "–", ha="center", va="center", fontsize=14, color="#999999")
    ax.tick_params(axis="y", rotation=0)
    ax.set_xlabel("opponent")
    ax.set_ylabel("league member")
    ax.set_title("Who beats whom, on the same seeds and conditions")
    fig.tight_layout()
    return fig


def opponent_frequencies(counts: Sequence[Sequence[int]], labels: Sequence[str] | None = None) -> plt.Figure:
    """Per generation, the share of training episodes played against each league member;
    ``labels`` names the members as the win-rate heatmap does (member 0 is the start)."""
    width = max(len(c) for c in counts)
    labels = list(labels) if labels is not None else ["start"] + [f"member {j}" for j in range(1, width)]
    if len(labels) < width:
        raise ValueError(f"{width} league members but {len(labels)} labels")
    shares = np.array([np.pad(np.asarray(c, float), (0, width - len(c))) for c in counts])
    shares = shares / np.maximum(shares.sum(axis=1, keepdims=True), 1)
    # one colour per member index, the same in every figure whatever the league's size
    palette = MEMBER_COLORS * (width // len(MEMBER_COLORS) + 1)
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    bottom = np.zeros(len(shares))
    gens = np.arange(1, len(shares) + 1)
    for j in range(width):
        ax.bar(gens, shares[:, j] * 100, bottom=bottom * 100, color=palette[j], label=labels[j])
        bottom += shares[:, j]
    ax.set_xticks(gens)
    ax.set_xlabel("generation being trained")
    ax.set_ylabel("episodes against (%)")
    ax.set_title("Opponent selection")
    ax.legend(fontsize=8, ncol=1, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    return fig


def suite_results(results: Mapping[str, Mapping[str, object]]) -> plt.Figure:
    """Mean return per condition for each agent, with the 95% CI of the mean.

    ``results`` maps agent -> condition -> EvalResult (as ``evaluate_suite`` returns)."""
    agents = list(results)
    conditions = list(next(iter(results.values())))
    fig, ax = plt.subplots(figsize=(9, 4.2))
    width = 0.8 / len(agents)
    x = np.arange(len(conditions))
    for i, agent in enumerate(agents):
        means = np.array([results[agent][c].mean for c in conditions])
        cis = np.array([results[agent][c].ci() for c in conditions])
        err = np.abs(cis.T - means)
        ax.bar(x + (i - (len(agents) - 1) / 2) * width, means, width, yerr=err, capsize=3,
               color=color(agent), label=agent)
    ax.set_xticks(x, conditions, rotation=20, ha="right")
    ax.set_ylabel("mean return (95% CI)")
    ax.set_title("The robustness suite")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


def gate_margins(diffs: Mapping[str, np.ndarray], near: float = 5.0, span: float = 20.0) -> plt.Figure:
    """Per kind of condition, the histogram of paired differences (candidate minus champion)
    on the gate's seeds, clipped to +-``span``; the band of near-ties shaded."""
    fig, axes = plt.subplots(1, len(diffs), figsize=(2.6 * len(diffs), 3.2), sharey=True)
    bins = np.arange(-span, span + 1, 1.0)
    for ax, (kind, d) in zip(np.atleast_1d(axes), diffs.items()):
        d = np.asarray(d, dtype=float)
        ax.axvspan(-near, near, color="#dddddd", zorder=0)
        ax.hist(np.clip(d, -span, span), bins=bins, color=color("self-play"))
        ax.axvline(0, color=NEUTRAL, lw=0.8)
        ax.set_title(f"{kind}: won {100 * np.mean(d > 0):.0f}%", fontsize=11)
    np.atleast_1d(axes)[0].set_ylabel("paired seeds")
    fig.supxlabel(f"candidate - champion (clipped at ±{span:g})", fontsize=11)
    fig.suptitle(f"Gate episodes, paired: candidate minus champion (within {near:g} points shaded)",
                 fontweight="bold")
    fig.tight_layout()
    return fig


def rescued_flights(table, summary, allowed: float | None = None) -> plt.Figure:
    """Left: per condition, a pilot's lost flights that one window of changed actions saved
    and those it did not (``summary``: :func:`lunarlab.rescue.rescue_summary`, its last row
    the suite), with the most failures a bar allows as a line on the total; right: the step
    at which each flight of ``table`` (:func:`lunarlab.rescue.rescue_table`) was lost."""
    rows = list(summary.index)
    conditions = rows[:-1]
    n_saved, n_lost = summary["saved"].to_numpy(), summary["lost"].to_numpy()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4.2), gridspec_kw={"width_ratios": [1.1, 1]})
    y = np.arange(len(rows))[::-1]
    ax.barh(y, n_lost - n_saved, color="#bbbbbb", label="not saved")
    saved = OTHER_COLORS[2]        # an outcome, not an agent
    ax.barh(y, n_saved, left=n_lost - n_saved, color=saved, label="saved by one window")
    if allowed is not None:
        ax.plot([allowed, allowed], [y[-1] - 0.45, y[-1] + 0.45], color=NEUTRAL, lw=2.5,
                label=f"the bar: at most {allowed:g} failures")
    ax.set_yticks(y, rows)
    ax.set_xlabel("lost flights")
    ax.set_title("The expert's lost flights")
    ax.legend(fontsize=9, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=1, frameon=False)
    shown = table.assign(kind=np.where(table["saved"], "saved", "not saved"))
    sns.stripplot(data=shown, x="steps", y="condition", hue="kind", order=list(conditions), ax=ax2,
                  palette={"saved": saved, "not saved": "#888888"}, jitter=0.25, size=4)
    ax2.set_xscale("log")
    ax2.set_xlabel("step at which the flight was lost (log scale)")
    ax2.set_ylabel("")
    ax2.set_title("When they were lost")
    ax2.legend(fontsize=9, title=None, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False,
               markerscale=1.5)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapter 8: every agent side by side

def agent_bars(results: Sequence, report: Mapping[str, tuple[float, float]] | None = None) -> plt.Figure:
    """Mean return per agent with its 95% CI (``results``: EvalResults), and the report's
    mean ± std (``report[label] = (mean, std)``, 20 episodes) as hollow diamonds beside them."""
    fig, ax = plt.subplots(figsize=(10.5, 4.2))
    for i, r in enumerate(results):
        lo, hi = r.ci()
        ax.bar(i, r.mean, 0.6, color=color(r.name), alpha=0.85)
        ax.errorbar(i, r.mean, yerr=[[r.mean - lo], [hi - r.mean]], color="black", capsize=5, lw=1.5,
                    label=f"ours: mean and 95% CI, {r.n} held-out seeds" if i == 0 else None)
    marked = [(i, report[r.name]) for i, r in enumerate(results) if report and r.name in report]
    for k, (i, (m, s)) in enumerate(marked):
        ax.errorbar(i + 0.38, m, yerr=s, fmt="D", mfc="white", mec="black", color="black", capsize=3,
                    label="the report: mean ± std (spread), 20 episodes" if k == 0 else None)
    ax.axhline(200, color="black", ls="--", lw=1, label="solved (200)")
    ax.set_xticks(np.arange(len(results)), wrapped([r.name for r in results]))
    ax.set_ylabel("return")
    ax.set_title("Every agent on the held-out seeds")
    ax.legend(fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def return_strips(results: Sequence) -> plt.Figure:
    """Every episode's return per agent (violin of the spread, one dot per episode, dots
    marked by outcome)."""
    import pandas as pd

    rows = [{"agent": r.name, "return": ret, "outcome": o}
            for r in results for ret, o in zip(r.returns, r.outcomes)]
    df = pd.DataFrame(rows)
    names = [r.name for r in results]
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    sns.violinplot(df, x="agent", y="return", hue="agent", order=names, hue_order=names,
                   palette={n: color(n) for n in names}, inner=None, cut=0, density_norm="width",
                   linewidth=0.8, alpha=0.35, legend=False, ax=ax)
    markers = {"landed": "o", "crashed": "X", "hovered": "s"}
    rng = np.random.default_rng(0)
    for i, r in enumerate(results):
        outcomes = np.asarray(r.outcomes)
        for outcome, m in markers.items():
            sel = outcomes == outcome
            ax.scatter(i + rng.uniform(-0.18, 0.18, sel.sum()), np.asarray(r.returns)[sel], marker=m, s=14,
                       color=color(r.name), edgecolor="black", linewidth=0.3)
    ax.axhline(200, color="black", ls="--", lw=1, label="solved (200)")
    # the outcome markers in no agent's colour, at a size that can be read
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], ls="", marker=m, ms=7, mfc="#b0b0b0", mec="black", mew=0.8, label=o)
               for o, m in markers.items()]
    handles += ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0), title="outcome")
    ax.set_xlabel("")
    ax.set_xticks(np.arange(len(names)), wrapped(names))
    ax.set_title("Returns, one dot per held-out seed")
    fig.tight_layout()
    return fig


def paired_heatmap(names: Sequence[str], mean: np.ndarray, excludes_zero: np.ndarray) -> plt.Figure:
    """Mean per-seed difference of returns, row agent minus column agent; cells whose 95% CI
    excludes 0 carry an asterisk, the others are shown pale."""
    import warnings

    mean, sig = np.asarray(mean, dtype=float), np.asarray(excludes_zero, dtype=bool)
    k = len(names)
    fig, ax = plt.subplots(figsize=(1.2 * k + 2.5, 0.9 * k + 1.5))
    limit = max(np.nanmax(np.abs(mean)), 1.0)
    def cell(v: float) -> str:
        text = f"{v:+.0f}"
        return "0" if text in ("+0", "-0") else text

    annot = np.array([["" if i == j else cell(mean[i, j]) + ("*" if sig[i, j] else "") for j in range(k)]
                      for i in range(k)])
    shown = np.where(np.eye(k, dtype=bool), np.nan, mean)
    with warnings.catch_warnings():   # seaborn 0.13 calls a colormap method matplotlib deprecates
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        # the same colours as the league's win rates: red, the row agent is better
        sns.heatmap(shown, annot=annot, fmt="", cmap="vlag", vmin=-limit, vmax=limit, center=0,
                    xticklabels=names, yticklabels=names, cbar_kws={"label": "mean difference (row - column)"},
                    ax=ax, linewidths=0.5, linecolor="white")
    for i in range(k):
        for j in range(k):
            if i != j and not sig[i, j]:
                ax.add_patch(plt.Rectangle((j, i), 1, 1, fill=True, color="white", alpha=0.55, lw=0))
    ax.set_xlabel("")
    ax.set_ylabel("")
    ax.grid(False)
    ax.set_title("Paired differences on the same seeds (* : 95% CI excludes 0)")
    ax.set_xticks(np.arange(k) + 0.5, wrapped(names), rotation=0, ha="center")
    ax.tick_params(axis="y", rotation=0)
    fig.tight_layout()
    return fig


def robustness_sweeps(sweeps: Mapping[str, Mapping[str, Sequence]], report_marks: Mapping[str, str] | None = None
                      ) -> plt.Figure:
    """Mean return (with its 95% CI) and failure rate against each perturbation parameter.

    ``sweeps[parameter][agent]`` is the list of ``(level, EvalResult)`` of one sweep; the top row
    shows the mean return, the bottom row the share of episodes that crashed or hovered.
    ``report_marks[agent]`` adds a note to the agent's legend label (e.g. fewer seeds)."""
    params = list(sweeps)
    agents = list(sweeps[params[0]])
    # an agent that flew exactly the flights of another (self-play that kept its start) is drawn
    # dashed and hollow on top of it, and says so
    twins = same_as({a: np.concatenate([r.returns for p in params for _, r in sweeps[p][a]]) for a in agents})
    fig, axes = plt.subplots(2, len(params), figsize=(4.2 * len(params), 7), sharey="row", squeeze=False)
    for j, param in enumerate(params):
        top, bottom = axes[0, j], axes[1, j]
        for agent, points in sweeps[param].items():
            levels = np.array([lv for lv, _ in points], dtype=float)
            means = np.array([r.mean for _, r in points])
            cis = np.array([r.ci() for _, r in points])
            fails = np.array([100 * r.failures / r.n for _, r in points])
            label = agent + (f" ({report_marks[agent]})" if report_marks and agent in report_marks else "")
            c = color(agent)
            style = dict(marker="o", lw=2, color=c)
            if agent in twins:
                label += f" (the same flights as {twins[agent]})"
                style.update(ls="--", mfc="white")
            top.plot(levels, means, label=label, **style)
            if agent not in twins:
                top.fill_between(levels, cis[:, 0], cis[:, 1], color=c, alpha=0.15)
            bottom.plot(levels, fails, label=label, **style)
        top.axhline(200, color="black", ls="--", lw=1)
        top.set_title(param, fontsize=13)
        bottom.set_xlabel(param, fontsize=12)
        bottom.set_ylim(bottom=-2)
        for a in (top, bottom):
            a.tick_params(labelsize=12)
    axes[0, 0].set_ylabel("mean return (band: 95% CI)", fontsize=12)
    axes[1, 0].set_ylabel("failures: crashed or hovered (%)", fontsize=12)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=11,
               bbox_to_anchor=(0.5, -0.01), frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


def experience_panels(points: Mapping[str, Mapping[str, float]], returns: Mapping[str, float],
                      curves: Mapping[str, tuple[Sequence[float], Sequence[float]]] | None = None,
                      kinds: Sequence[str] = ("environment steps", "expert labels", "simulated steps")
                      ) -> plt.Figure:
    """Sample efficiency in one figure: the held-out mean return of each agent against each
    kind of experience it consumed (``points[agent][kind]``; agents that used none of a kind
    are left out of its panel), log scale; ``curves[agent] = (xs, ys)`` adds a learning curve
    to the first panel."""
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.3 * len(kinds), 4.2), sharey=True)
    for ax, kind in zip(np.atleast_1d(axes), kinds):
        used = {a: p[kind] for a, p in points.items() if p.get(kind, 0) > 0}
        for agent, x in used.items():
            ax.scatter([x], [returns[agent]], s=90, color=color(agent), edgecolor="black", zorder=3, label=agent)
        # labels below their points, but of two close points (within a factor 3 in x and 10
        # points of return) the higher one's label goes above, or the second's if they are level
        order = sorted(used, key=used.get)
        above = dict.fromkeys(order, False)
        for a, b in zip(order, order[1:]):
            dy = returns[b] - returns[a]
            if used[b] < 3 * used[a] and abs(dy) < 10:
                if abs(dy) < 3:
                    above[b] = not above[a]
                else:
                    above[a if dy < 0 else b] = True
        if used:     # room on the right for the labels of the rightmost points
            ax.set_xscale("log")
            lo, hi = np.log10(ax.get_xlim())
            ax.set_xlim(10 ** lo, 10 ** (hi + 0.25 * (hi - lo)))
            lo, hi = np.log10(ax.get_xlim())
        width_px = ax.get_position().width * fig.get_figwidth() * fig.dpi
        for agent in order:
            # a label that would still run past the right spine goes on its point's left
            right = (np.log10(used[agent]) - lo) / (hi - lo) + (6 + 6.5 * len(agent)) / width_px > 0.98
            ax.annotate(agent, (used[agent], returns[agent]), textcoords="offset points", fontsize=10,
                        xytext=((-6 if right else 6), 6 if above[agent] else -14), ha="right" if right else "left")
        if kind == kinds[0] and curves:
            for agent, (xs, ys) in curves.items():
                ax.plot(xs, ys, color=color(agent), lw=1.2, alpha=0.7, label=f"{agent}: validation during training")
        if not used:
            ax.text(0.5, 0.5, "no agent of this checkout\nused this kind", ha="center", va="center",
                    transform=ax.transAxes, color="gray")
        ax.axhline(200, color="black", ls="--", lw=1)
        ax.set_xlabel(kind + " (log scale)", fontsize=12)
        ax.set_title(kind, fontsize=13)
        ax.tick_params(labelsize=12)
    np.atleast_1d(axes)[0].set_ylabel("mean return", fontsize=12)
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=11, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    return fig


def ci_width_curve(n_episodes: Sequence[int], widths: Mapping[str, Sequence[float]],
                   marks: Mapping[str, float] | None = None) -> plt.Figure:
    """Width of a 95% CI against the number of evaluation episodes, one line per quantity
    (``widths[label][k]`` at ``n_episodes[k]``); ``marks[label] = y`` draws a horizontal
    reference (a difference the CI must be narrower than to tell two agents apart).
    Means take their agent's colour; differences of two agents are black and grey."""
    fig, ax = plt.subplots(figsize=(9, 4.2))
    pair_styles = iter(zip([OTHER_COLORS[0], OTHER_COLORS[4]] * 5, "s^vDPXs^vD"))
    # a line within 5% of an earlier one would hide it: drawn on top, dashed, as a wider ring, and named
    twins = same_as(widths, rtol=0.05)
    rings = {}
    for label, w in widths.items():
        if label.startswith("mean"):
            style = dict(ls="-", marker="o", color=color(label.split(": ", 1)[-1]))
        else:
            c, m = next(pair_styles)
            style = dict(ls="--", marker=m, color=c)
        if label in twins:
            twin = twins[label]
            root = twin
            while root in twins:
                root = twins[root]
            rings[root] = rings.get(root, 0) + 1
            k = rings[root]
            style.update(ls=":", mfc="none", mew=1.8, ms=6 + 3 * k, lw=1.6)
            same = "=" if np.array_equal(np.asarray(w, dtype=float), np.asarray(widths[twin], dtype=float)) else "≈"
            label += f" ({same} {twin.split(': ', 1)[-1]})"
        ax.plot(n_episodes, w, label=label, **{"lw": 2, **style})
    for label, y in (marks or {}).items():
        ax.axhline(y, color="gray", ls=":", lw=1.2)
        ax.annotate(label, (n_episodes[-1], y), xytext=(-4, -3), textcoords="offset points", ha="right",
                    va="top", fontsize=8, color="gray")
    ax.axvline(20, color="black", ls=":", lw=1)
    ax.annotate("the report's 20 episodes", (20, ax.get_ylim()[1]), xytext=(4, -12), textcoords="offset points",
                fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(n_episodes, [str(n) for n in n_episodes])
    ax.set_xlabel("evaluation episodes")
    ax.set_ylabel("width of the 95% CI (return)")
    ax.set_title("How many flights a verdict needs")
    ax.legend(fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


PIPELINE = (
    # (label, chapter, training signal, (x, y))
    ("heuristic", "chapter 1", "hand-built rules", (0.0, 1.6)),
    ("expert", "chapter 3", "reward", (0.0, 0.0)),
    ("BC", "chapter 4", "demonstrations", (3.0, 0.0)),
    ("DAgger", "chapter 5", "labels on its own states", (6.0, 0.0)),
    ("self-play", "chapter 6", "its own past versions", (9.0, 1.1)),
    ("MCTS", "chapter 7", "search, DAgger prior", (9.0, -1.1)),
    ("weak prior", "chapter 7", "one demo, cloned", (3.0, -2.3)),
    ("MCTS net", "chapter 7", "its own searches", (6.0, -2.3)),
)
# (from, to, label): an edge longer than 3 in x is drawn as an arc over the boxes between,
# one that goes straight down leaves its box's bottom
PIPELINE_EDGES = (("expert", "BC", "flies demos"), ("BC", "DAgger", "first fit"),
                  ("expert", "DAgger", "labels its states"), ("DAgger", "self-play", "starts from"),
                  ("DAgger", "MCTS", "prior"), ("expert", "weak prior", "flies one demo"),
                  ("weak prior", "MCTS net", "starts from"))
# boxes that are a step of a chapter, not an agent chapter 8 scores: drawn in grey
PIPELINE_STEPS = ("weak prior",)


def pipeline(missing: Sequence[str] = ()) -> plt.Figure:
    """The course's pipeline: which agent learns from which, and from what signal; chapter 8
    scores all of them with one protocol (the grey box, chapter 7's weak prior, is a
    starting point, not an agent it scores). Agents in ``missing`` (not built in this
    checkout) are drawn dashed."""
    from matplotlib.patches import FancyBboxPatch

    pos = {label: xy for label, _, _, xy in PIPELINE}
    w, h = 2.1, 1.1
    fig, ax = plt.subplots(figsize=(11, 5.6))
    for a, b, text in PIPELINE_EDGES:
        (x0, y0), (x1, y1) = pos[a], pos[b]
        ls = "--" if b in missing else "-"
        if abs(x1 - x0) > 3:       # the expert labels DAgger's states: an arc over BC
            start, end, style = (x0 + 0.3, y0 + h / 2), (x1 - 0.3, y1 + h / 2), "arc3,rad=-0.25"
            mid = ((x0 + x1) / 2, y0 + h / 2 + 0.72)
        elif y1 < y0 - h:          # a box well below: from this box's bottom to the other's left side
            start, end, style = (x0, y0 - h / 2 - 0.05), (x1 - w / 2 - 0.05, y1), "angle,angleA=-90,angleB=180"
            mid = (x0 + 0.12, (y0 + y1) / 2 - 0.1)
        else:
            start, end, style = (x0 + w / 2, y0), (x1 - w / 2, y1), "arc3,rad=0"
            mid = ((x0 + x1) / 2, (y0 + y1) / 2 + 0.08)
        ha, va = "center", "bottom"
        if y1 > y0 and abs(x1 - x0) <= 3:      # rising edge: the label just left of it, above the box
            level = max((y0 + y1) / 2, y0 + h / 2 + 0.2)
            along = x0 + w / 2 + (x1 - x0 - w) * (level - y0) / (y1 - y0)
            ha, va, mid = "right", "center", (along - 0.1, level)
        elif y1 < y0 - h:                      # down and across: the label beside the descent
            ha = "left"
        elif y1 < y0:                          # falling edge: on its upper right side
            ha, mid = "left", (mid[0] + 0.12, mid[1])
        elif abs(x1 - x0) <= 3:                # between two boxes side by side: one word a line
            text = text.replace(" ", "\n")
        ax.annotate("", xy=end, xytext=start, arrowprops=dict(arrowstyle="-|>", color="#555555", lw=1.4,
                                                              connectionstyle=style, ls=ls, shrinkA=1, shrinkB=1))
        ax.text(*mid, text, ha=ha, va=va, fontsize=8.5, color="#444444")
    for label, chapter, signal, (x, y) in PIPELINE:
        c = "#8c8c8c" if label in PIPELINE_STEPS else color(label)
        dashed = label in missing
        ax.add_patch(FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0.05",
                                    facecolor="white" if dashed else c, edgecolor=c if dashed else "none",
                                    lw=2 if dashed else 0, ls="--" if dashed else "-"))
        ink = c if dashed else "white"
        ax.text(x, y + 0.27, label, ha="center", va="center", fontsize=11, weight="bold", color=ink)
        ax.text(x, y - 0.02, chapter + (", not built yet" if dashed else ""), ha="center", va="center",
                fontsize=8.5, color=ink)
        ax.text(x, y - 0.29, signal, ha="center", va="center", fontsize=8.5, color=ink, style="italic")
    ax.set_xlim(-1.3, 10.4)
    ax.set_ylim(-3.1, 2.4)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("Who learns from whom, and from what (chapter 8 scores all but the grey box the same way)")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ chapter 7: MCTS

def snapshot_fidelity(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], first_contact: int | None,
                      floor: float = 1e-8, title: str = "How faithful is a copy of the world?") -> plt.Figure:
    """Observation error against step, log scale, one line per way of copying the world.

    ``curves`` maps a label to ``(steps, errors)``; errors of exactly zero (a bit-exact
    replay) are drawn at ``floor``. The real run's first leg contact is marked.
    """
    fig, ax = plt.subplots(figsize=(8, 4.2))
    colors = itertools.cycle([OTHER_COLORS[i] for i in (0, 1, 3, 2, 5, 4)])   # copies of the world are not agents
    near = []       # the curves' levels (log10) over the steps before the first contact
    for (label, (steps, err)), c in zip(curves.items(), colors):    # more curves than colours: they repeat
        steps, err = np.asarray(steps), np.maximum(np.asarray(err, dtype=float), floor)
        ax.plot(steps, err, lw=1.8, color=c, label=label)
        if first_contact is not None:
            near += list(np.log10(err[(steps >= first_contact - 30) & (steps <= first_contact)]))
    if first_contact is not None:
        ax.axvline(first_contact, color=NEUTRAL, ls="--", lw=1)
        # the label, level, left of the line, in the widest empty band of those steps
        levels = np.sort([np.log10(floor), *near, np.log10(30)])
        k = int(np.argmax(np.diff(levels)))
        ax.annotate("first leg contact", (first_contact, 10 ** ((levels[k] + levels[k + 1]) / 2)), xytext=(-5, 0),
                    textcoords="offset points", ha="right", va="center", fontsize=9, color=NEUTRAL)
    ax.axhline(floor, color="#999999", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_ylim(floor / 3, 30)
    ax.set_xlabel("step of the real episode")
    ax.set_ylabel(f"max |observation error| (0 drawn at {floor:g})")
    ax.set_title(title)
    ax.legend(fontsize=9, loc="center left")
    fig.tight_layout()
    return fig


def root_decision(visits: Sequence[float], priors: Sequence[float], values: Sequence[float],
                  action_names: Sequence[str], title: str = "One decision, opened up") -> plt.Figure:
    """Per action at the root of one search: visit counts, prior probabilities and mean
    simulated returns (q; unvisited actions left blank), side by side. The action
    taken (most visits) is drawn in the MCTS colour, the others in grey."""
    visits, priors, values = (np.asarray(x, dtype=float) for x in (visits, priors, values))
    chosen = int(np.argmax(visits))
    colors = [color("MCTS") if i == chosen else "#b0b0b0" for i in range(len(action_names))]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8))
    y = np.arange(len(action_names))
    for ax, data, label in zip(axes, (visits, priors, values),
                               ("visits N(s, a)", "prior P(s, a) (softened)", "mean return Q(s, a)")):
        shown = np.nan_to_num(data, nan=0.0)
        ax.barh(y, shown, color=colors)
        for i, v in enumerate(data):
            text = "not tried" if np.isnan(v) else (f"{v:.0f}" if label.startswith("visits") else f"{v:.2f}"
                                                    if label.startswith("prior") else f"{v:.1f}")
            ax.annotate(text, (shown[i], i), xytext=(3 if shown[i] >= 0 else -5, 0), textcoords="offset points",
                        ha="left" if shown[i] >= 0 else "right", va="center", fontsize=9,
                        bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none"))
        ax.axvline(0, color=NEUTRAL, lw=0.8)
        ax.set_title(label, fontsize=11)
        ax.set_yticks(y, action_names if ax is axes[0] else [""] * len(y))
        ax.invert_yaxis()
        lo, hi = min(0.0, np.nanmin(shown)), max(0.0, np.nanmax(shown))
        pad = 0.35 * (hi - lo if hi > lo else 1.0)
        right = 0.6 * (hi - lo if hi > lo else 1.0) if np.isnan(data).any() else pad    # room for "not tried"
        ax.set_xlim(lo - (pad if lo < 0 else 0), max(hi, 0.0) + right)
    fig.suptitle(title, fontweight="bold")
    fig.tight_layout()
    return fig


def return_vs_simulations(results: Mapping[int, object], prior_name: str = "the prior alone") -> plt.Figure:
    """Mean return (with its 95% CI) and share of landings against the simulations per
    decision (a decision may hold its action for several steps); ``results[0]`` is the
    prior flying alone (the zero point)."""
    budgets = sorted(results)
    means = np.array([results[b].mean for b in budgets])
    ci = np.array([results[b].ci() for b in budgets])
    landed = np.array([100 * np.mean(np.asarray(results[b].outcomes) == "landed") for b in budgets])
    x = np.arange(len(budgets))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax.errorbar(x, means, yerr=[means - ci[:, 0], ci[:, 1] - means], color=color("MCTS"), marker="o",
                capsize=4, lw=1.8)
    bx.plot(x, landed, color=color("MCTS"), marker="o", lw=1.8)
    labels = [prior_name if b == 0 else str(b) for b in budgets]
    for a, ylabel in ((ax, "mean return (95% CI)"), (bx, "landed (%)")):
        a.set_xticks(x, labels, fontsize=9)
        a.set_xlabel("simulations per decision")
        a.set_ylabel(ylabel)
    bx.set_ylim(0, 105)
    n = results[budgets[0]].n
    fig.suptitle(f"What more search buys ({n} development seeds)", fontweight="bold")
    fig.tight_layout()
    return fig


def mcts_generations(history: Mapping, reference: Mapping[str, float] | None = None) -> plt.Figure:
    """MCTS self-play per generation: the training loss (cross-entropy to the search's
    sharpened visit targets, mean per generation with its spread over updates) and the greedy
    network's mean return on development seeds (generation 0: the start); the kept
    generation ringed. ``reference``: horizontal lines (label -> return)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 3.8))
    losses = [np.asarray(l, dtype=float) for l in history["loss"]]
    gens = np.arange(1, len(losses) + 1)
    ax.plot(gens, [l.mean() for l in losses], color=color("MCTS net"), marker="o", lw=1.8, label="mean")
    ax.fill_between(gens, [np.percentile(l, 10) for l in losses], [np.percentile(l, 90) for l in losses],
                    color=color("MCTS net"), alpha=0.2, label="10-90% of updates")
    ax.set_xticks(gens)
    ax.set_xlabel("generation")
    ax.set_ylabel("cross-entropy to\nthe sharpened visits")
    ax.set_title("Training loss", fontsize=11)
    ax.legend(fontsize=9)
    dev = np.asarray(history["dev_mean"], dtype=float)
    bx.plot(np.arange(len(dev)), dev, color=color("MCTS net"), marker="o", lw=1.8, label="greedy network")
    best = int(history["best_generation"])
    bx.scatter([best], [dev[best]], s=180, facecolor="none", edgecolor="black", zorder=3, label="kept")
    for i, (label, value) in enumerate((reference or {}).items()):
        bx.axhline(value, color=color(label), ls="--", lw=1.2, label=label)
    lo, hi = min(dev.min(), *(reference or {}).values()), max(dev.max(), *(reference or {}).values())
    pad = 0.08 * (hi - lo) if hi > lo else 1.0
    bx.set_ylim(lo - pad, hi + pad)     # nothing on the spines
    bx.set_xticks(np.arange(len(dev)))
    bx.set_xlabel("generation (0: the start)")
    bx.set_ylabel("mean return,\ndevelopment seeds")
    bx.set_title("Average evaluation reward", fontsize=11)
    bx.legend(fontsize=9)
    fig.suptitle("MCTS self-play across generations", fontweight="bold")
    fig.tight_layout()
    return fig


def search_actions(counts: Sequence[Sequence[int]], action_names: Sequence[str]) -> plt.Figure:
    """The actions the search selected in the planned episodes, share per generation
    (seaborn), one row of bars per action."""
    import pandas as pd

    rows = [{"generation": g + 1, "action": action_names[a], "share": c[a] / max(sum(c), 1)}
            for g, c in enumerate(counts) for a in range(len(action_names))]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    sns.barplot(pd.DataFrame(rows), x="action", y="share", hue="generation", palette="crest", ax=ax)
    ax.set_ylabel("share of the planner's actions")
    ax.set_xlabel("")
    ax.set_title("The actions the search selected, by generation")
    ax.legend(title="generation", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig
