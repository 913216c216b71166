"""The report's aggregation (known answers on hand-written run summaries) and the CSV tracker."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from navhrl.report import aggregate, build_report, find_runs
from navhrl.stages.navigate_table2 import ordering
from navhrl.tracking import Tracker


def _nav_run(
    folder: Path,
    paradigm: str,
    seed: int,
    conv,
    reward: float,
    length: float,
    random=None,
    validation=(0.0, 0.0, 0.0),
) -> None:
    folder.mkdir(parents=True)
    subgoals = int(paradigm.split("-")[1]) if paradigm.startswith("HRL") else 0
    summary = {
        "stage": "navigate",
        "paradigm": paradigm,
        "seed": seed,
        "table2": {
            "subgoals": subgoals,
            "episodes": 1000,
            "convergence_episode": conv,
            "final_reward": reward,
            "avg_trajectory_length": length,
            "success_rate": 1.0 if conv is not None else 0.0,
            **({} if random is None else {"success_rate_random_starts": random}),
        },
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    with (folder / "learning_curve.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["episode", "reward", "success", "val_success"])
        for episode, val in zip((0, 500, 1000), validation, strict=True):
            writer.writerow([episode, reward * episode / 1000, float(episode == 1000), val])


@pytest.fixture()
def sweep(tmp_path) -> Path:
    hrl14 = {"random": 0.9, "validation": (0.0, 0.95, 1.0)}
    _nav_run(tmp_path / "0" / "navigate-hrl", "HRL-14", 0, 400, 1.6, 420.0, **hrl14)
    hrl14 = {"random": 0.7, "validation": (0.1, 0.89, 0.9)}
    _nav_run(tmp_path / "1" / "navigate-hrl", "HRL-14", 1, 600, 1.8, 380.0, **hrl14)
    _nav_run(tmp_path / "2" / "navigate-hrl", "HRL-6", 0, None, -0.2, 900.0)
    _nav_run(
        tmp_path / "3" / "navigate-ddqn", "D-DQN", 0, None, 0.0, 1000.0, validation=(0, 0.9, 1)
    )
    return tmp_path


def test_table2_means_and_spreads_over_seeds(sweep) -> None:
    rows = {r["paradigm"]: r for r in aggregate(find_runs([sweep])["navigate"])}
    assert list(rows) == ["HRL-6", "HRL-14", "D-DQN"]  # by subgoals, the baseline last
    hrl = rows["HRL-14"]
    assert hrl["runs"] == 2 and hrl["converged_runs"] == 2 and hrl["seeds"] == [0, 1]
    assert hrl["convergence_episodes"] == pytest.approx((500.0, 100.0))
    assert hrl["final_reward"] == pytest.approx((1.7, 0.1))
    assert hrl["avg_trajectory_length"] == pytest.approx((400.0, 20.0))
    assert hrl["success_rate_random_starts"] == pytest.approx((0.8, 0.1))
    assert math.isnan(rows["HRL-6"]["success_rate_random_starts"][0])  # no figure: no mean
    assert hrl["paper_convergence_episodes"] == 27_600
    assert rows["HRL-6"]["converged_runs"] == 0
    assert math.isnan(rows["HRL-6"]["convergence_episodes"][0])
    # first validation >= 90%: 500 and 1000 (0.89 is not enough), D-DQN 500, HRL-6 never
    assert hrl["validated_runs"] == 2 and hrl["first_validation_episodes"] == (750.0, 250.0)
    assert rows["D-DQN"]["first_validation_episodes"] == (500.0, 0.0)
    assert rows["HRL-6"]["validated_runs"] == 0
    assert ordering(list(rows.values())) == (
        "By the first validation >= 90% (mean over the runs that reached it): D-DQN (0.5k) < "
        "HRL-14 (0.8k); never: HRL-6. Every HRL paradigm before D-DQN: no."
    )


def test_report_writes_the_page_and_skips_its_own_folder(sweep) -> None:
    result = build_report([sweep], sweep / "report")
    assert result["navigation_runs"] == 4
    table = (sweep / "report" / "table2.md").read_text()
    cells = ["HRL-14", "14", "2", "2/2", "0.5k ± 0.1k", "0.8k ± 0.2k (2/2)", "1.70 ± 0.10"]
    cells += ["400.0 ± 20.0"]
    assert "| " + " | ".join([*cells, "1.00 ± 0.00", "0.80 ± 0.10"]) + " |" in table
    page = (sweep / "report" / "index.html").read_text()
    assert "src='figure9.png'" in page and (sweep / "report" / "figure9.png").stat().st_size > 0
    (sweep / "report" / "summary.json").write_text(json.dumps({"stage": "navigate"}))
    assert build_report([sweep], sweep / "report")["navigation_runs"] == 4  # rebuilt in place


def test_report_of_an_empty_folder_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(ValueError, match="no run summaries"):
        build_report([tmp_path], tmp_path / "report")
    with pytest.raises(FileNotFoundError, match="not a folder"):
        find_runs([tmp_path / "missing"])


def test_tracker_writes_every_numeric_metric_to_csv(tmp_path) -> None:
    tracker = Tracker(tmp_path, {"seed": 0}, mode="disabled")
    tracker.log("navigate/HRL-14", {"reward": 1.5, "nested": {"loss": 0.25}, "name": "x"}, step=7)
    tracker.log_summary("timing", {"total_seconds": 3, "ok": True})
    with (tmp_path / "metrics.csv").open() as f:
        rows = [(r["stage"], r["step"], r["key"], float(r["value"])) for r in csv.DictReader(f)]
    assert rows == [
        ("navigate/HRL-14", "7", "reward", 1.5),
        ("navigate/HRL-14", "7", "nested/loss", 0.25),
        ("timing", "", "total_seconds", 3.0),
        ("timing", "", "ok", 1.0),
    ]


def test_tracker_mode_typo_is_an_error(tmp_path) -> None:
    with pytest.raises(ValueError, match="'ofline'"):
        Tracker(tmp_path, {}, mode="ofline")


def test_curves_of_runs_evaluated_at_different_episodes_are_interpolated() -> None:
    from navhrl.stages.navigate_figures import curves_on_common_grid

    run_a = [{"episode": e, "reward": r} for e, r in ((0, 0.0), (500, 1.0), (1000, 2.0))]
    run_b = [{"episode": e, "reward": r} for e, r in ((0, 0.0), (510, 0.51), (990, 0.99))]
    episodes, values = curves_on_common_grid([run_a, run_b], "reward")
    # run a's grid up to the shorter run's end, and that end: the last evaluations stay in
    assert episodes.tolist() == [0, 500, 990]
    assert values[:, 1] == pytest.approx([1.0, 0.5])
    assert values[:, 2] == pytest.approx([1.98, 0.99])


def test_figure9_shows_the_validation_starts_and_the_kept_policy() -> None:
    """The report's Figure 9 gets a validation panel when every run has validation rows; the
    stage's marks the kept policy's episode and plots the validation success as it was."""
    from navhrl.report import figure9 as report_figure9
    from navhrl.stages.navigate_figures import figure9

    rows = [
        {"episode": e, "reward": r, "success": s, "val_success": v}
        for e, r, s, v in ((0, -1.0, 0.0, 0.1), (500, 1.6, 1.0, 0.9), (1000, -1.2, 0.0, 0.5))
    ]
    runs = [{"paradigm": "HRL-14", "curve": rows}, {"paradigm": "D-DQN", "curve": rows}]
    assert len(report_figure9(runs).axes) == 3
    old = [{k: v for k, v in row.items() if k != "val_success"} for row in rows]
    assert len(report_figure9([{"paradigm": "HRL-14", "curve": old}]).axes) == 2
    fig = figure9(rows, "HRL-14", kept_episode=500)
    ax, twin = fig.axes
    labels = ax.get_legend().get_texts()
    assert "kept policy (500)" in [t.get_text() for t in labels]
    line = next(
        li for li in twin.get_lines() if li.get_label() == "success rate, validation starts"
    )
    assert line.get_ydata().tolist() == [0.1, 0.9, 0.5]


def test_the_report_words_the_stage_metrics_as_the_stages_do() -> None:
    from navhrl.report import _stage_metrics
    from navhrl.stages.cells_analysis import cells_headline
    from navhrl.stages.maps_analysis import maps_headline

    cells = {
        "place_cells": {
            "position_error_knn": 0.404,
            "heading_error_deg_knn": 91.25,
            "H_dir_median": 0.981,
            "H_pos_median": 0.505,
        }
    }
    maps = {
        "pc_gwr": {"nodes": 14, "localization_error_median": 7.44, "chance_error_median": 20.31},
        "hd_gwr": {"nodes": 8, "orientation_error_deg_median": 19.36},
    }
    assert cells_headline(cells) == [
        (
            "place_cells",
            "k-NN position error 0.40, heading error 91.2 deg, median H_dir 0.98 / H_pos 0.51",
        )
    ]
    assert maps_headline(maps) == [
        ("PC-GWR", "14 nodes on the place cells, localization error median 7.4 (chance 20.3)"),
        ("HD-GWR", "8 nodes, orientation error median 19.4 deg"),
    ]
    diffused = {**maps, "pc_gwr": {**maps["pc_gwr"], "input": "diffused code, 20 steps"}}
    assert maps_headline(diffused)[0] == (
        "PC-GWR",
        "14 nodes on the diffused code, 20 steps, localization error median 7.4 (chance 20.3)",
    )
    runs = {"cells": [{"metrics": cells}], "maps": [{"metrics": maps}]}
    assert _stage_metrics(runs) == cells_headline(cells) + maps_headline(maps)
