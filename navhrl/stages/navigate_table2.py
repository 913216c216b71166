"""Table 2 (Section 5.4.2) of one run or of many: each paradigm's convergence, first validation,
reward, length and success, mean and spread over seeds, beside the paper's Table 2. The
navigate stage writes it for its run, the report over every run it finds."""

from __future__ import annotations

import csv
import io
import math
import statistics
from typing import Any

from navhrl.markdown import markdown_table

__all__ = [
    "PAPER_TABLE2",
    "SOLVED",
    "TABLE2_HEADER",
    "aggregate",
    "first_validation",
    "ordering",
    "paradigm_order",
    "table2_cells",
    "table2_csv",
    "table2_markdown",
]


#: Table 2 of the paper: paradigm -> (convergence episodes, reward, avg. trajectory length);
#: D-DQN is the converged row (75.0k episodes; after 44k: reward -0.1, length 875.3)
PAPER_TABLE2: dict[str, tuple[float, float, float]] = {
    "HRL-6": (34_700, 1.85, 450.3),
    "HRL-14": (27_600, 1.7, 426.7),
    "HRL-30": (39_200, 1.4, 510.8),
    "D-DQN": (75_000, 2.0, 370.6),
}


def paradigm_order(name: str) -> tuple[int, int, str]:
    """HRL-<n> by subgoals, then any other name (the baseline) in alphabetical order."""
    number = name.split("-", 1)[1] if name.startswith("HRL-") else ""
    if number.isdigit():
        return 0, int(number), name
    return 1, 0, name


#: the success rate an evaluation needs to count as solved (the convergence rule's threshold)
SOLVED = 0.9


def first_validation(curve: list[dict[str, float]], threshold: float = SOLVED) -> float | None:
    """The first evaluation episode of a learning curve at which the greedy policy reached the
    target from at least ``threshold`` of the validation starts (random starts of their own
    seed), or ``None`` if none did (or the curve has no validation column)."""
    for row in curve:
        value = row.get("val_success", math.nan)
        if math.isfinite(value) and value >= threshold:
            return row["episode"]
    return None


def _mean_std(values: list[float]) -> tuple[float, float]:
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), statistics.pstdev(values) if len(values) > 1 else 0.0


def aggregate(nav_runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table 2 per paradigm: mean and std over seeds of each run's Table 2 columns (success:
    the final evaluation's, through the live chain, from the fixed start and from random
    starts; a run without the random-start figure is left out of that mean), and of the first
    episode at which each run validated at >= 90% (:func:`first_validation`; over the runs
    that did)."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for run in nav_runs:
        groups.setdefault(run["paradigm"], []).append(run)
    rows = []
    for name in sorted(groups, key=paradigm_order):
        group = groups[name]
        t2 = [r["table2"] for r in group]
        conv = [t["convergence_episode"] for t in t2 if t["convergence_episode"] is not None]
        firsts = [first_validation(r.get("curve", [])) for r in group]
        reached = [f for f in firsts if f is not None]
        paper = PAPER_TABLE2.get(name, (math.nan, math.nan, math.nan))
        rows.append(
            {
                "paradigm": name,
                "subgoals": t2[0]["subgoals"],
                "runs": len(group),
                "seeds": sorted({r.get("seed") for r in group}, key=str),
                "episodes": min(t["episodes"] for t in t2),
                "converged_runs": len(conv),
                "convergence_episodes": _mean_std([float(c) for c in conv]),
                "validated_runs": len(reached),
                "first_validation_episodes": _mean_std(reached),
                "final_reward": _mean_std([t["final_reward"] for t in t2]),
                "avg_trajectory_length": _mean_std([t["avg_trajectory_length"] for t in t2]),
                "success_rate": _mean_std([t["success_rate"] for t in t2]),
                "success_rate_random_starts": _mean_std(
                    [t.get("success_rate_random_starts") for t in t2]
                ),
                "paper_convergence_episodes": paper[0],
                "paper_reward": paper[1],
                "paper_avg_trajectory_length": paper[2],
            }
        )
    return rows


def _fmt(ms: tuple[float, float], digits: int = 2) -> str:
    mean, std = ms
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _k(episodes: float) -> str:
    return "-" if not math.isfinite(episodes) else f"{episodes / 1000:.1f}k"


TABLE2_HEADER = (
    "Paradigm",
    "Subgoals",
    "Runs",
    "Converged",
    "Convergence episodes",
    "First validation >= 90%",
    "Reward",
    "Avg. trajectory length",
    "Success",
    "Success, random starts",
    "Episodes",
    "Paper: convergence / reward / length",
)


def table2_cells(row: dict[str, Any]) -> list[str]:
    conv = row["convergence_episodes"]
    conv_text = "-" if not math.isfinite(conv[0]) else f"{_k(conv[0])} ± {_k(conv[1])}"
    paper = (
        f"{_k(row['paper_convergence_episodes'])} / {row['paper_reward']:g} / "
        f"{row['paper_avg_trajectory_length']:g}"
        if math.isfinite(row["paper_reward"])
        else "-"
    )
    return [
        row["paradigm"],
        str(row["subgoals"]),
        str(row["runs"]),
        f"{row['converged_runs']}/{row['runs']}",
        conv_text,
        _first_validation_text(row),
        _fmt(row["final_reward"]),
        _fmt(row["avg_trajectory_length"], 1),
        _fmt(row["success_rate"]),
        _fmt(row["success_rate_random_starts"]),
        str(row["episodes"]),
        paper,
    ]


def _first_validation_text(row: dict[str, Any]) -> str:
    mean, std = row["first_validation_episodes"]
    if not math.isfinite(mean):
        return f"- (0/{row['runs']})"
    return f"{_k(mean)} ± {_k(std)} ({row['validated_runs']}/{row['runs']})"


def ordering(rows: list[dict[str, Any]]) -> str:
    """The paradigms in the order of their mean first validation >= 90% (the runs that reached
    it), and whether every hierarchical one came before the flat baseline: one sentence."""
    timed = sorted(
        (r["first_validation_episodes"][0], r["paradigm"])
        for r in rows
        if math.isfinite(r["first_validation_episodes"][0])
    )
    if not timed:
        return "No run validated at >= 90%."
    order = " < ".join(f"{name} ({_k(episode)})" for episode, name in timed)
    never = [r["paradigm"] for r in rows if not math.isfinite(r["first_validation_episodes"][0])]
    text = f"By the first validation >= 90% (mean over the runs that reached it): {order}"
    text += f"; never: {', '.join(never)}." if never else "."
    flat = [e for e, name in timed if not name.startswith("HRL")]
    hrl = [e for e, name in timed if name.startswith("HRL")]
    if flat and hrl:
        before = max(hrl) < min(flat)
        text += " Every HRL paradigm before D-DQN: " + ("yes." if before else "no.")
    return text


def table2_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    fields = [
        "paradigm",
        "subgoals",
        "runs",
        "converged_runs",
        "convergence_episodes_mean",
        "convergence_episodes_std",
        "validated_runs",
        "first_validation_episodes_mean",
        "first_validation_episodes_std",
        "final_reward_mean",
        "final_reward_std",
        "avg_trajectory_length_mean",
        "avg_trajectory_length_std",
        "success_rate_mean",
        "success_rate_std",
        "success_rate_random_starts_mean",
        "success_rate_random_starts_std",
        "episodes",
        "paper_convergence_episodes",
        "paper_reward",
        "paper_avg_trajectory_length",
    ]
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    for r in rows:
        out = {k: r[k] for k in fields if k in r}
        means = ("convergence_episodes", "final_reward", "avg_trajectory_length", "success_rate")
        for k in (*means, "success_rate_random_starts", "first_validation_episodes"):
            out[f"{k}_mean"], out[f"{k}_std"] = r[k]
        writer.writerow(out)
    return buf.getvalue()


def table2_markdown(rows: list[dict[str, Any]]) -> str:
    """Table 2 of :func:`aggregate`'s rows as a markdown table."""
    return markdown_table(TABLE2_HEADER, [table2_cells(r) for r in rows])
