"""The whole pipeline as one command, cached stages, Hydra multirun sweeps (joblib and
submitit_local), resuming a killed sweep job, tracking and the report (issue 6)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}
APP = [sys.executable, "-m", "navhrl.cli"]


def _run(args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    proc = subprocess.run([*APP, *args], env=ENV, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def pipeline_runs(tmp_path_factory) -> tuple[Path, Path]:
    """`navhrl debug=smoke` twice with one cache: the first run makes everything (the two
    agents side by side, `pipeline.parallel`), the second, one agent after the other, finds
    every stage's artefact in the cache."""
    root = tmp_path_factory.mktemp("pipeline")
    runs = root / "first", root / "second"
    for run, parallel in zip(runs, ("true", "false"), strict=True):
        _run(["debug=smoke", f"paths.cache_dir={root}/cache", f"hydra.run.dir={run}",
              f"pipeline.parallel={parallel}", "threads=2"])  # fmt: skip
    return runs


def test_main_job_runs_every_stage_and_writes_the_report(pipeline_runs) -> None:
    run, _ = pipeline_runs
    index = _json(run / "pipeline.json")
    assert index["stages"] == [
        "explore", "cells", "maps", "navigate-hrl", "navigate-ddqn", "report"
    ]  # fmt: skip
    figures = ["explore/figure4.png", "cells/figure5.png", "cells/figure6.png", "maps/figure7.png",
               "navigate-hrl/figure9.png", "navigate-hrl/figure10.png"]  # fmt: skip
    for figure in figures:
        assert (run / figure).stat().st_size > 5_000, figure
    report = run / "report"
    page = (report / "index.html").read_text()
    for name in ("figure9.png", "figure4.png", "figure5.png", "figure7.png", "figure10.png"):
        assert f"src='{name}'" in page and (report / name).is_file()
    assert "HRL-6" in page and "D-DQN" in page and "Table 1" in page
    rows = (report / "table2.csv").read_text().splitlines()
    assert rows[0].startswith("paradigm,") and len(rows) == 3
    hrl = _json(run / "navigate-hrl" / "summary.json")
    ddqn = _json(run / "navigate-ddqn" / "summary.json")
    # the baseline is the same schedule with the flat agent: 12 episodes (debug=smoke), and up
    # to 3 more that end in the last batched step of its 4 robots
    assert 12 <= hrl["table2"]["episodes"] <= 15 and 12 <= ddqn["table2"]["episodes"] <= 15
    assert (hrl["paradigm"], ddqn["paradigm"]) == ("HRL-6", "D-DQN")
    # the baseline trained in its own process, with its own log, and the pose-grid cache was
    # built in another while the maps were fitted
    assert "final evaluation" in (run / "navigate-ddqn" / "navigate.log").read_text()
    assert "pose-grid cache: " in (run / "maps" / "pose_cache.log").read_text()


def test_main_job_tracks_to_csv_and_offline_wandb(pipeline_runs) -> None:
    run, _ = pipeline_runs
    lines = (run / "metrics.csv").read_text().splitlines()
    assert lines[0] == "time,stage,step,key,value"
    keys = {tuple(line.split(",")[1:4:2]) for line in lines[1:]}
    expected = [("timing", "cells_seconds"), ("navigate/HRL-6", "reward"),
                ("navigate/D-DQN", "env_steps_per_s"), ("timing", "total_seconds")]  # fmt: skip
    for stage, key in expected:
        assert (stage, key) in keys, (stage, key)
    offline = list((run / "wandb").glob("offline-run-*"))
    assert len(offline) == 1 and (offline[0] / "files").is_dir()


def test_second_run_reuses_every_cached_stage(pipeline_runs) -> None:
    _, run = pipeline_runs
    assert _json(run / "explore" / "summary.json")["cache_hit"] is True
    assert _json(run / "cells" / "summary.json")["training"] == {}
    for agent in ("navigate-hrl", "navigate-ddqn"):
        summary = _json(run / agent / "summary.json")
        assert summary["resumed_from"] is not None  # the finished agent, from the cache
        assert summary["throughput"]["new_episodes"] == 0


def test_a_fresh_start_over_trained_agents_fails_before_the_first_stage(pipeline_runs) -> None:
    """`agent.resume=false` where the job's agents are trained would overwrite them: refused
    at start-up, before any stage runs, naming the checkpoint and what to do."""
    cache = pipeline_runs[0].parent / "cache"
    run = pipeline_runs[0].parent / "fresh"
    proc = subprocess.run(
        [*APP, "debug=smoke", "agent.resume=false", "tracking=disabled",
         f"paths.cache_dir={cache}", f"hydra.run.dir={run}"],
        env=ENV, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode != 0
    assert "holds a later run" in proc.stderr and "agent.resume=true" in proc.stderr
    assert not (run / "explore").exists()


def _sweep(tmp_path: Path, launcher: list[str], seeds: str) -> Path:
    sweep = tmp_path / "sweep"
    _run(["-m", "debug=smoke", "map.nodes=4,6", f"seed={seeds}", "pipeline.baseline_agent=null",
          "tracking=disabled", "threads=1", f"paths.cache_dir={tmp_path}/cache",
          f"hydra.sweep.dir={sweep}", *launcher], timeout=900)  # fmt: skip
    return sweep


def _check_sweep(sweep: Path, seeds: set[int]) -> None:
    jobs = sorted(p for p in sweep.iterdir() if p.name.isdigit())
    assert len(jobs) == 2 * len(seeds)
    trained = [j for j in jobs if _json(j / "cells" / "summary.json")["training"]]
    rendered = [j for j in jobs if not _json(j / "explore" / "summary.json")["cache_hit"]]
    assert len(trained) == 1 and len(rendered) == 1  # encoders trained once, shared by all
    result = _run(["report", str(sweep)])
    assert f"{len(jobs)} navigation runs" in result.stdout
    table = (sweep / "report" / "table2.md").read_text()
    runs = len(seeds)
    assert f"| HRL-4 | 4 | {runs} |" in table and f"| HRL-6 | 6 | {runs} |" in table
    assert {_json(j / "navigate-hrl" / "summary.json")["seed"] for j in jobs} == seeds


@pytest.mark.slow
def test_sweep_with_the_joblib_launcher(tmp_path) -> None:
    sweep = _sweep(tmp_path, ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], "0,1")
    _check_sweep(sweep, {0, 1})


@pytest.mark.slow
def test_sweep_with_the_submitit_local_launcher(tmp_path) -> None:
    """Two jobs, one seed: the launcher, not the grid, is under test (the joblib sweep above
    covers seeds)."""
    launcher = ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=20"]
    _check_sweep(_sweep(tmp_path, launcher, "1"), {1})


def test_killed_sweep_job_resumes_from_its_checkpoint(pipeline_runs, tmp_path) -> None:
    """A sweep job killed mid-training leaves its agent's checkpoint in the cache; re-running
    the sweep (a new sweep folder) continues from it and finishes the run. (The encoders and
    maps come from the pipeline runs' cache; the agent, with its own seed, is new.)"""
    cache = pipeline_runs[0].parent / "cache"
    args = ["-m", "debug=smoke", "seed=3", "pipeline.baseline_agent=null", "tracking=disabled",
            "agent.episodes=120", "agent.checkpoint_every=12", "agent.eval_every=120",
            f"paths.cache_dir={cache}"]  # fmt: skip
    first = tmp_path / "first"
    before = set((cache / "agents").iterdir())
    proc = subprocess.Popen(
        [*APP, *args, f"hydra.sweep.dir={first}"],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 600  # a loaded 2-core machine needs ~300 s
    latest = None
    while time.monotonic() < deadline and proc.poll() is None:
        new = set((cache / "agents").iterdir()) - before
        found = [p / "checkpoints" / "latest.json" for p in new]
        found = [p for p in found if p.is_file()]
        if found:
            latest = found[0]
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert latest is not None, "no checkpoint appeared before the job ended"
    assert not (first / "0" / "navigate-hrl" / "summary.json").exists(), "killed too late"
    second = tmp_path / "second"
    _run([*args, f"hydra.sweep.dir={second}"])
    summary = _json(second / "0" / "navigate-hrl" / "summary.json")
    assert summary["resumed_from"] is not None and "ep-" in summary["resumed_from"]
    resumed_at = int(Path(summary["resumed_from"]).name.split("-")[1])
    assert 0 < resumed_at < 120
    episodes = summary["table2"]["episodes"]  # up to 3 more end in the last batched step
    assert 120 <= episodes <= 123
    assert summary["throughput"]["new_episodes"] == episodes - resumed_at


CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")


def _browser():
    """Debian's headless Chromium through its ChromeDriver (.ci/run installs both; a missing
    browser skips the test locally and fails it when NAVHRL_REQUIRE_BROWSER=1)."""
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        if os.environ.get("NAVHRL_REQUIRE_BROWSER") == "1":
            pytest.fail("NAVHRL_REQUIRE_BROWSER=1 but Debian's chromium/chromium-driver is missing")
        pytest.skip("Debian's chromium and chromium-driver are not installed")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync",
                 "--window-size=1300,1000"):  # fmt: skip
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)


def test_report_page_loads_in_a_real_browser(pipeline_runs, tmp_path) -> None:
    from selenium.webdriver.common.by import By

    page = pipeline_runs[0] / "report" / "index.html"
    driver = _browser()
    try:
        driver.get(page.as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map("
            "i => [i.getAttribute('src'), i.complete, i.naturalWidth, i.naturalHeight])"
        )
        tables = driver.find_elements(By.TAG_NAME, "table")
        headings = [h.text for h in driver.find_elements(By.TAG_NAME, "h2")]
        first_rows = [t.find_elements(By.TAG_NAME, "tr")[1].text for t in tables]
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        driver.save_screenshot(str(tmp_path / "report.png"))
    finally:
        driver.quit()
    assert errors == []
    assert len(images) >= 6
    for src, complete, width, height in images:
        assert complete and width > 100 and height > 100, src
    assert "Table 2" in headings and any(h.startswith("Table 1") for h in headings)
    assert len(tables) == 2 and first_rows[0].startswith("HRL-6")
    assert (tmp_path / "report.png").stat().st_size > 10_000


def test_a_failing_sweep_job_does_not_lose_the_others(pipeline_runs, tmp_path) -> None:
    """One job of a joblib sweep fails (a 1-node map is an error); the sweep reports the
    failure, the other job's results are complete and the report aggregates them."""
    cache = pipeline_runs[0].parent / "cache"
    sweep = tmp_path / "sweep"
    proc = subprocess.run(
        [*APP, "-m", "debug=smoke", "map.nodes=1,6", "pipeline.baseline_agent=null",
         "tracking=disabled", "threads=1", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
         f"paths.cache_dir={cache}", f"hydra.sweep.dir={sweep}"],
        env=ENV, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode != 0 and "n_nodes must be >= 2, got 1" in proc.stderr
    assert not (sweep / "0" / "pipeline.json").exists()
    assert _json(sweep / "1" / "navigate-hrl" / "summary.json")["paradigm"] == "HRL-6"
    assert "1 navigation runs" in _run(["report", str(sweep)]).stdout


def test_a_failing_worker_is_logged_before_the_stage_beside_it_ends(caplog) -> None:
    """The work beside a stage (the pose-grid cache, the baseline agent) runs in a spawned
    process; when it fails, the job's log says so at once, while the stage here goes on, and
    the error is raised when that stage ends."""
    import math
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from navhrl.pipeline import _log_failure

    caplog.set_level("ERROR", logger="navhrl.pipeline")
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=context) as pool:
        future = pool.submit(math.sqrt, -1.0)
        future.add_done_callback(_log_failure("navigate-ddqn", "navigate-hrl"))
        deadline = time.monotonic() + 60
        while not caplog.records and time.monotonic() < deadline:
            time.sleep(0.05)  # the stage here is still running
        assert [r.getMessage() for r in caplog.records] == [
            "navigate-ddqn failed beside navigate-hrl: ValueError: math domain error "
            "(raised when navigate-hrl ends)"
        ]
        with pytest.raises(ValueError, match="math domain error"):
            future.result()
    ok = ProcessPoolExecutor(1, mp_context=context)
    with ok:
        done = ok.submit(math.sqrt, 4.0)
        done.add_done_callback(_log_failure("the pose-grid cache", "maps"))
        assert done.result() == 2.0
    assert len(caplog.records) == 1  # a worker that succeeds logs nothing
