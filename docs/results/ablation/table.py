"""The paper-scale ablation table: the default recipe minus one change at a time, HRL-14.

Reads ``paper.json`` (the ablation runs) and ``../paper-scale/robots-256.json`` (the default
recipe's runs on the same cells and maps) and prints one Markdown row per change, both seeds in
each cell (seed 0 ; seed 1, the percentages seed 0 / seed 1):

    python docs/results/ablation/table.py

Columns: the first training-time evaluation with >= 90% success from the fixed start and on the
validation starts; the convergence episode (the report's rule,
``navhrl.stages.navigate_analysis.convergence_episode``: the reward stays within 10% of its final
plateau from there on, the last five evaluations at >= 90% mean success); how many fixed-start
evaluations after the first >= 90% fall below 90%, and how many from episode 30,000 on
(at 0%); the kept policy's final success through the live chain from the fixed start and from
random starts (256 greedy episodes each).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from navhrl.stages.navigate_table2 import SOLVED, first_validation

HERE = Path(__file__).resolve().parent
DEFAULT_RUNS = HERE.parent / "paper-scale" / "robots-256.json"
ABLATION_RUNS = HERE / "paper.json"
SEEDS = (0, 1)
LATE_EPISODE = 30_000


def _evaluations(run: dict) -> list[dict[str, float]] | None:
    """The training-time evaluations, or None where the record keeps only their count."""
    rows = run["training_evaluations"] if "training_evaluations" in run else run["evaluations"]
    if not isinstance(rows, list):
        return None
    keys = ("episode", "success", "val_success")
    return [{k: float(row[k]) for k in keys} for row in rows]


def _first_fixed(evaluations: Iterable[dict[str, float]]) -> int | None:
    return next((int(e["episode"]) for e in evaluations if e["success"] >= SOLVED), None)


def _episode(value: float | None) -> str:
    return "-" if value is None else f"{int(value):,}"


def _percent(value: float) -> str:
    return f"{100 * value:.1f}".removesuffix(".0")


def run_cells(run: dict) -> dict[str, str]:
    """One run's column values, as the findings' tables state them."""
    evaluations = _evaluations(run)
    final = run["final_success"]
    kept = {"fixed": _percent(final["live_fixed"]), "random": _percent(final["live_random"])}
    converged = _episode(run["table2"]["convergence_episode"])
    if evaluations is None:
        missing = dict.fromkeys(("first", "below", "late"), "not recorded")
        return {**missing, "converged": converged, **kept}
    first_fixed = _first_fixed(evaluations)
    after = [e for e in evaluations if first_fixed is not None and e["episode"] > first_fixed]
    below = sum(e["success"] < SOLVED for e in after)
    late = [e for e in evaluations if e["episode"] >= LATE_EPISODE]
    late_below = sum(e["success"] < SOLVED for e in late)
    late_zero = sum(e["success"] == 0 for e in late)
    return {
        "first": f"{_episode(first_fixed)} / {_episode(first_validation(evaluations))}",
        "converged": converged,
        "below": f"{below} of {len(after)}",
        "late": f"{late_below} of {len(late)} ({late_zero})",
        **kept,
    }


def _join(cells: list[dict[str, str]], key: str, sep: str = " ; ") -> str:
    return sep.join(cell[key] for cell in cells)


def table(default: dict[str, dict], ablations: dict[str, dict]) -> list[str]:
    """Markdown lines: the default recipe first, then each ablation with both seeds."""
    names = dict.fromkeys(key.rsplit("-s", 1)[0] for key in ablations)
    rows = [("default recipe", [default[f"hrl-s{s}"] for s in SEEDS])]
    for name in names:
        runs = [ablations.get(f"{name}-s{s}") for s in SEEDS]
        if all(runs):
            rows.append((f"`{name}`", runs))
    lines = [
        "| recipe | first >= 90%: fixed start / validation | converged | below 90% after the first"
        f" >= 90% | below 90% from {LATE_EPISODE:,} on (at 0%) | kept policy, live: fixed start |"
        " random starts |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, runs in rows:
        cells = [run_cells(run) for run in runs]
        columns = [_join(cells, key) for key in ("first", "converged", "below", "late")]
        percents = [_join(cells, key, " / ") + "%" for key in ("fixed", "random")]
        lines.append("| " + " | ".join([label, *columns, *percents]) + " |")
    return lines


def main() -> None:
    default = json.loads(DEFAULT_RUNS.read_text())["runs"]
    ablations = json.loads(ABLATION_RUNS.read_text())["runs"]
    print("\n".join(table(default, ablations)))


if __name__ == "__main__":
    main()
