"""Sum up a build log: where the time of a cold build went, artifact by artifact.

    LUNARLAB_BUILD_LOG=_build/build-log.jsonl make test      # or make book; any run that trains
    .venv/bin/python benchmarks/build_log.py _build/build-log.jsonl [--top 25]

Each line of the log is one build (``lunarlab.artifacts``). An artifact built inside
another (a student inside an evaluation, say) is counted in both; the "own" columns
subtract the builds nested directly inside, so that they add up. Builds are grouped
by kind (the artifact's name before its key).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict


def own_times(rows: list[dict]) -> list[dict]:
    """Each row with ``own_seconds`` and ``own_cpu``: its time minus that of the builds
    run directly inside it (in its process or a worker it forked, one level deeper,
    within its span). Wall seconds of builds in parallel workers may sum to more
    than the span they ran in; CPU seconds add up."""
    for r in rows:
        r["end"] = r["started"] + r["seconds"]
    for r in rows:
        inner = [q for q in rows if r["pid"] in (q["pid"], q.get("ppid")) and q["depth"] == r["depth"] + 1
                 and r["started"] <= q["started"] and q["end"] <= r["end"] + 0.5]
        r["own_seconds"] = r["seconds"] - sum(q["seconds"] for q in inner)
        r["own_cpu"] = r["cpu_seconds"] - sum(q["cpu_seconds"] for q in inner)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("log")
    parser.add_argument("--top", type=int, default=25, help="kinds to list (default 25)")
    args = parser.parse_args()
    with open(args.log) as f:
        rows = own_times([json.loads(line) for line in f if line.strip()])
    kinds: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        kinds[r["artifact"].rsplit("-", 1)[0]].append(r)
    span = max(r["end"] for r in rows) - min(r["started"] for r in rows)
    total_cpu = sum(r["own_cpu"] for r in rows)
    print(f"{len(rows)} builds over {span / 60:.1f} min of wall clock; {total_cpu / 60:.1f} CPU minutes in all")
    print(f"{'kind':<34} {'builds':>6} {'own wall min':>12} {'own CPU min':>11}")
    ordered = sorted(kinds.items(), key=lambda kv: -sum(r["own_cpu"] for r in kv[1]))
    for kind, rs in ordered[:args.top]:
        print(f"{kind:<34} {len(rs):>6} {sum(r['own_seconds'] for r in rs) / 60:>12.1f} "
              f"{sum(r['own_cpu'] for r in rs) / 60:>11.1f}")


if __name__ == "__main__":
    main()
