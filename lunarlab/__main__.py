"""The course's command line: ``python -m lunarlab COMMAND ...``.

Each command is one function ``cmd_NAME(args) -> int`` (the exit status) and
one ``add_NAME(subparsers)`` that declares its arguments; :data:`COMMANDS`
lists them in the order ``--help`` shows them. To add a command, write the two
functions and append them to :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# ------------------------------------------------------------ check


def add_check(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("check", help="run a student's notebook and grade each exercise",
                       description="Run NOTEBOOK from its folder in a fresh python3 kernel (the file is not "
                                   "changed) and print one verdict per exercise: correct; wrong, with the "
                                   "input, the expected and the actual value; or not attempted. Exit status: "
                                   "0 if nothing is wrong, 1 if an exercise is wrong or a cell failed, 2 if "
                                   "NOTEBOOK is missing or not a course chapter.")
    p.add_argument("notebook", type=Path, help="a chapter notebook, e.g. student/01-mdp.ipynb")
    p.add_argument("--timeout", type=int, default=1800, help="seconds allowed per cell (default 1800)")
    return p


def cmd_check(args) -> int:
    from .grading import NotAChapter, find_exercises, grade, load_chapter

    try:
        nb, chapter = load_chapter(args.notebook)
    except NotAChapter as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not find_exercises(nb):
        print(f"{args.notebook} (chapter {chapter}): no exercises in this chapter, nothing to grade")
        return 0
    print(f"running {args.notebook} from {Path(args.notebook).resolve().parent} ...", file=sys.stderr, flush=True)
    result = grade(args.notebook, timeout=args.timeout)
    print(result.report())
    return 0 if result.passed else 1


# ------------------------------------------------------------ table, evaluate, record (chapter 8)

def _add_condition(p: argparse.ArgumentParser) -> None:
    from .envs import ROBUSTNESS_SUITE

    g = p.add_argument_group("condition (default: the nominal world)")
    g.add_argument("--wind", type=float, metavar="POWER", help="wind power, 0 to 20")
    g.add_argument("--turbulence", type=float, metavar="POWER",
                   help="turbulence power, 0 to 2 (default with --wind: a tenth of the wind, as in the suite)")
    g.add_argument("--gravity", type=float, metavar="G", help="gravity, in (-12, 0); the nominal world is -10")
    g.add_argument("--push", type=float, metavar="SIZE", help="extra initial shove, 0 to 3")
    g.add_argument("--condition", choices=list(ROBUSTNESS_SUITE), metavar="NAME",
                   help="one of the robustness suite's conditions: " + "; ".join(ROBUSTNESS_SUITE))


def _condition(args):
    """The Perturbation the options ask for (a clear ValueError when a value is out of range)."""
    from .envs import ROBUSTNESS_SUITE, Perturbation

    fields = {"wind_power": args.wind, "turbulence_power": args.turbulence, "gravity": args.gravity,
              "push": args.push}
    given = {k: v for k, v in fields.items() if v is not None}
    if args.condition:
        if given:
            raise ValueError("give either --condition or --wind/--turbulence/--gravity/--push, not both")
        return ROBUSTNESS_SUITE[args.condition]
    if args.wind is not None and args.turbulence is None:
        given["turbulence_power"] = min(args.wind / 10, 2.0)
    return Perturbation(**given)


def _seeds(which: str, episodes: int) -> tuple[int, ...]:
    from .envs import DEV_SEEDS, EVAL_SEEDS

    pool = {"eval": EVAL_SEEDS, "dev": DEV_SEEDS}[which]
    if not 1 <= episodes <= len(pool):
        raise ValueError(f"--episodes must lie in 1..{len(pool)} for --seeds {which}, got {episodes}")
    return tuple(pool[:episodes])


def _agent_name(value: str) -> str:
    from .agents import AGENTS

    if value not in AGENTS:
        raise argparse.ArgumentTypeError(f"unknown agent {value!r}: allowed are {', '.join(AGENTS)}")
    return value


def _add_seeds(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--seeds", choices=["dev", "eval"], default=default,
                   help=f"development seeds (tuning) or the held-out evaluation seeds (default {default})")
    p.add_argument("--episodes", type=int, default=100, help="episodes, one per seed (default 100)")


def add_table(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("table", help="the reward table of every agent, with its training cost",
                       description="Evaluate every agent (each loaded or trained through the cache) and print "
                                   "chapter 8's reward table: mean, spread, 95% CI of the mean, outcomes, "
                                   "environment steps, expert labels, simulated steps and training CPU minutes.")
    p.add_argument("--agents", nargs="+", type=_agent_name, metavar="AGENT",
                   help="which agents (default: every agent this checkout provides)")
    _add_seeds(p, "eval")
    _add_condition(p)
    return p


def add_evaluate(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("evaluate", help="score one agent under the evaluation protocol",
                       description="Fly AGENT greedily, one episode per seed, and print its mean, spread, "
                                   "95% CI and outcomes.")
    p.add_argument("agent", type=_agent_name, metavar="AGENT", help="one of the course's agents")
    _add_seeds(p, "dev")
    _add_condition(p)
    return p


def add_record(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("record", help="record one episode of an agent as an animated GIF",
                       description="Fly AGENT greedily on one seed and save the episode as a looping GIF "
                                   "(under 2 MB, plays offline).")
    p.add_argument("agent", type=_agent_name, metavar="AGENT", help="one of the course's agents")
    p.add_argument("--seed", type=int, required=True, help="the episode's seed")
    p.add_argument("--out", type=Path, required=True, help="where to write the GIF (FILE.gif)")
    _add_condition(p)
    return p


def _fail(message) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def cmd_table(args) -> int:
    from . import agents
    from .progress import progress_bar

    try:
        condition, seeds = _condition(args), _seeds(args.seeds, args.episodes)
        names = args.agents or agents.available()
        loaded, results = [], []
        for name in progress_bar(names, desc="agents", mininterval=0.5):
            loaded.append(agents.load(name))
            results.append(loaded[-1].evaluate(seeds, condition))
    except (ValueError, agents.AgentUnavailable) as exc:
        return _fail(exc)
    import pandas as pd

    where = "nominal world" if condition.is_default else str(condition)
    print(f"{len(seeds)} {args.seeds} seeds, {where}")
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(agents.comparison_table(loaded, results).to_string())
    return 0


def cmd_evaluate(args) -> int:
    from . import agents

    try:
        condition, seeds = _condition(args), _seeds(args.seeds, args.episodes)
        agent = agents.load(args.agent)
        result = agent.evaluate(seeds, condition)
    except (ValueError, agents.AgentUnavailable) as exc:
        return _fail(exc)
    where = "nominal world" if condition.is_default else str(condition)
    print(f"{result.n} {args.seeds} seeds, {where}")
    print(result)
    return 0


def cmd_record(args) -> int:
    from . import agents
    from .recording import record

    try:
        condition = _condition(args)
        agent = agents.load(args.agent)
        if agent.policy is None:
            raise ValueError(f"agent {args.agent!r} has no policy to fly step by step; it cannot be recorded")
        rec = record(agent.policy, args.seed, args.out, condition)
    except (ValueError, agents.AgentUnavailable) as exc:
        return _fail(exc)
    print(f"wrote {rec.path} ({rec.size_bytes / 1e3:.0f} kB, {rec.frames_kept} frames): {rec.caption(agent.label)}")
    return 0


# ------------------------------------------------------------ the parser

COMMANDS = [
    ("check", add_check, cmd_check),
    ("table", add_table, cmd_table),
    ("evaluate", add_evaluate, cmd_evaluate),
    ("record", add_record, cmd_record),
]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m lunarlab", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, add, run in COMMANDS:
        add(sub).set_defaults(run=run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
