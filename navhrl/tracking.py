"""Experiment tracking: a CSV log that is always written, and wandb (offline by default).

A pipeline job opens one :class:`Tracker` (``tracking`` config group) and the stages report to it
through :func:`log_metrics`, :func:`log_figures` and :func:`log_summary`. Every metric lands in
``metrics.csv`` of the run folder (long format: stage, step, key, value, time), so results can be
read without wandb; with ``tracking.mode=offline`` (default) wandb writes its run under
``<run>/wandb/`` and nothing leaves the machine until ``wandb sync <run>/wandb/offline-run-*``.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = [
    "MODES",
    "Recording",
    "Tracker",
    "log_figures",
    "log_metrics",
    "log_summary",
    "tracking",
]

log = logging.getLogger(__name__)

MODES = ("offline", "online", "disabled")
CSV_FIELDS = ("time", "stage", "step", "key", "value")

_active: Tracker | Recording | None = None


def _flat(values: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a nested mapping as ``{"a/b": value}``."""
    out: dict[str, float] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{name}/"))
        elif isinstance(value, (bool, int, float)):
            out[name] = float(value)
    return out


class Tracker:
    """One job's metrics: appended to ``run_dir/metrics.csv`` and, unless ``mode="disabled"``,
    logged to a wandb run (``offline`` or ``online``) with the resolved config."""

    def __init__(
        self,
        run_dir: str | Path,
        config: Mapping[str, Any],
        mode: str = "offline",
        project: str = "navhrl",
        entity: str | None = None,
        group: str | None = None,
        tags: list[str] | None = None,
        name: str | None = None,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"tracking.mode must be one of {MODES}, got {mode!r}")
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.run_dir / "metrics.csv"
        self.mode = mode
        self._wandb_step = 0
        self.run = None
        if mode != "disabled":
            import wandb

            self.run = wandb.init(
                mode=mode,
                dir=str(self.run_dir),
                project=project,
                entity=entity,
                group=group,
                tags=list(tags or []),
                name=name,
                config=dict(config),
                settings=wandb.Settings(console="off", silent=True),
                reinit="create_new",
            )
            log.info("wandb %s run in %s", mode, self.run.dir)

    def log(self, stage: str, metrics: Mapping[str, Any], step: int | None = None) -> None:
        """Append the numeric entries of ``metrics`` (nested: ``a/b``) under ``stage``."""
        flat = _flat(metrics)
        if not flat:
            return
        new = not self.csv_path.is_file()
        now = time.time()
        with self.csv_path.open("a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(CSV_FIELDS)
            for key, value in flat.items():
                writer.writerow((f"{now:.3f}", stage, "" if step is None else step, key, value))
        if self.run is not None:
            payload = {f"{stage}/{k}": v for k, v in flat.items() if math.isfinite(v)}
            if step is not None:
                payload[f"{stage}/step"] = step
            self.run.log(payload, step=self._wandb_step)
            self._wandb_step += 1

    def log_figures(self, stage: str, paths: list[str | Path]) -> None:
        """Attach PNG figures to the wandb run (the CSV log lists nothing for them)."""
        if self.run is None:
            return
        import wandb

        images = {
            f"{stage}/{Path(p).stem}": wandb.Image(str(p)) for p in paths if Path(p).is_file()
        }
        if images:
            self.run.log(images, step=self._wandb_step)
            self._wandb_step += 1

    def log_summary(self, stage: str, summary: Mapping[str, Any]) -> None:
        """A stage's final numbers: wandb's run summary and the CSV log."""
        flat = _flat(summary)
        self.log(stage, flat)
        if self.run is not None:
            for key, value in flat.items():
                self.run.summary[f"{stage}/{key}"] = value

    def finish(self, failed: bool = False) -> None:
        if self.run is not None:
            self.run.finish(exit_code=1 if failed else 0)
            self.run = None


class Recording:
    """A stand-in tracker that keeps every call, for a stage run in another process: the
    calls travel back with its result and :meth:`replay` hands them to the job's tracker."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple]] = []

    def log(self, stage: str, metrics: Mapping[str, Any], step: int | None = None) -> None:
        self.calls.append(("log", (stage, dict(_flat(metrics)), step)))

    def log_figures(self, stage: str, paths: list[str | Path]) -> None:
        self.calls.append(("log_figures", (stage, [str(p) for p in paths])))

    def log_summary(self, stage: str, summary: Mapping[str, Any]) -> None:
        self.calls.append(("log_summary", (stage, dict(_flat(summary)))))

    def finish(self, failed: bool = False) -> None:
        pass

    def replay(self, tracker: Tracker | None = None) -> None:
        """Send the recorded calls to ``tracker`` (default: the active one), in order."""
        target = tracker if tracker is not None else _active
        if target is not None:
            for method, args in self.calls:
                getattr(target, method)(*args)


@contextmanager
def tracking(tracker: Tracker | Recording) -> Iterator[Tracker | Recording]:
    """Make ``tracker`` the one the stages report to, and close it at the end."""
    global _active
    previous, _active = _active, tracker
    failed = True
    try:
        yield tracker
        failed = False
    finally:
        _active = previous
        tracker.finish(failed=failed)


def log_metrics(stage: str, metrics: Mapping[str, Any], step: int | None = None) -> None:
    """Report metrics to the active tracker (nothing when none is active, e.g. in a library
    call outside a pipeline job)."""
    if _active is not None:
        _active.log(stage, metrics, step)


def log_figures(stage: str, run_dir: str | Path, names: list[str]) -> None:
    if _active is not None:
        _active.log_figures(stage, [Path(run_dir) / n for n in names])


def log_summary(stage: str, summary: Mapping[str, Any]) -> None:
    if _active is not None:
        _active.log_summary(stage, summary)


def sweep_group() -> str | None:
    """The sweep folder's name when running under Hydra multirun (wandb's default group)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
    except (ImportError, ValueError):
        return None
    if hc.mode is not None and hc.mode.name == "MULTIRUN":
        return os.path.basename(os.path.normpath(hc.sweep.dir))
    return None
