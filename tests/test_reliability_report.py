"""The report escapes every value it writes from a run's files (issue 21)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from navhrl.report import build_report

SCRIPT = "<script>alert(2)</script>"


def _nav_run(folder: Path, seed, paradigm: str = "HRL-14") -> None:
    folder.mkdir(parents=True)
    summary = {
        "stage": "navigate",
        "paradigm": paradigm,
        "seed": seed,
        "table2": {
            "subgoals": 14,
            "episodes": 1000,
            "convergence_episode": 400,
            "final_reward": 1.5,
            "avg_trajectory_length": 400.0,
            "success_rate": 1.0,
        },
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    with (folder / "learning_curve.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["episode", "reward", "success"])
        writer.writerows([[0, 0.0, 0.0], [1000, 1.5, 1.0]])
    (folder / "table1.md").write_text(
        "| Episode | Subgoals |\n|---|---|\n| 1000 | <img src=x onerror=alert(3)> |\n"
    )


def test_injected_values_come_out_as_text(tmp_path) -> None:
    _nav_run(tmp_path / "0" / "navigate-hrl", SCRIPT, paradigm=f"HRL-14{SCRIPT}")
    result = build_report([tmp_path], tmp_path / "report")
    page = Path(result["html"]).read_text()
    md = Path(result["markdown"]).read_text()
    table2 = (tmp_path / "report" / "table2.md").read_text()
    for text in (page, md, table2):
        assert "<script" not in text and "<img src=x" not in text
    assert "seed &lt;script&gt;alert(2)&lt;/script&gt;" in page
    assert "seed &lt;script&gt;alert(2)&lt;/script&gt;" in md
    assert "&lt;img src=x onerror=alert(3)&gt;" in page and "&lt;img src=x" in md


def test_plain_values_are_unchanged(tmp_path) -> None:
    _nav_run(tmp_path / "0" / "navigate-hrl", 7)
    result = build_report([tmp_path], tmp_path / "report")
    md = Path(result["markdown"]).read_text()
    assert "## Table 1 (HRL-14, seed 7)" in md
    assert "| HRL-14 | 14 | 1 | 1/1 | 0.4k ± 0.0k | - (0/1) | 1.50 ± 0.00 | 400.0 ± 0.0 |" in md
