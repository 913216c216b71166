"""The results report: every run under one or more folders (a run, a multirun sweep, several)
aggregated into one static page that opens offline.

* Figure 9: greedy evaluation reward vs training episodes, mean and spread (min-max band,
  standard deviation as a darker band) over seeds per paradigm, with the success rate;
* Table 2 (the navigate stage's own :mod:`navhrl.stages.navigate_table2`): convergence episodes,
  first validation >= 90%, final reward, average trajectory length and success per paradigm
  (mean +- std over seeds; markdown and CSV), next to the paper's numbers, and the paradigms'
  order by the first validation;
* Table 1: H_DQN's subgoal per PC-GWR node during training (the first HRL-14 run, else the first
  HRL run);
* Figures 4-7 and 10 of the earlier stages (the first run that has them).

``navhrl report <folder> [<folder> ...] [--out <folder>]`` writes ``index.html``, ``report.md``,
``table2.md``, ``table2.csv``, ``figure9.png`` and copies of the stage figures into ``--out``
(default ``<first folder>/report``).
"""

from __future__ import annotations

import argparse
import csv
import html
import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from navhrl.io import atomic_write_text
from navhrl.markdown import markdown_table, md_text
from navhrl.stages.cells_analysis import cells_headline
from navhrl.stages.maps_analysis import maps_headline
from navhrl.stages.navigate_figures import figure9_over_seeds
from navhrl.stages.navigate_table2 import (
    PAPER_TABLE2,
    TABLE2_HEADER,
    aggregate,
    ordering,
    paradigm_order,
    table2_cells,
    table2_csv,
    table2_markdown,
)
from navhrl.viz import save_figure

__all__ = ["PAPER_TABLE2", "aggregate", "build_report", "find_runs", "report_main"]

#: stage figures shown on the page: file -> caption
STAGE_FIGURES = {
    "figure4.png": "Figure 4: the arena from above with the exploration path, and a panorama",
    "figure5.png": "Figure 5: firing maps of place cells and head-direction cells",
    "figure6.png": "Figure 6: directional vs spatial entropy of the learned cells",
    "figure7.png": "Figure 7: PC-GWR over the arena and HD-GWR with preferred headings",
    "figure10.png": "Figure 10: a greedy trajectory over the PC-GWR (start, middle, end)",
}


def _read_curve(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def find_runs(folders: Sequence[str | Path]) -> dict[str, list[dict[str, Any]]]:
    """Every stage summary (``summary.json``) under ``folders``: ``{"navigate": [...], "explore":
    [...], ...}``, each entry the summary plus its ``dir`` (and the learning curve for
    navigation runs). Report folders are skipped, so reports can be rebuilt in place."""
    runs: dict[str, list[dict[str, Any]]] = {}
    seen: set[Path] = set()
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"report: {folder} is not a folder")
        for path in sorted(folder.rglob("summary.json")):
            if "report" in path.relative_to(folder).parts[:-1] or path.resolve() in seen:
                continue
            seen.add(path.resolve())
            try:
                summary = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(f"report: {path} is not valid JSON ({err})") from err
            stage = summary.get("stage")
            if stage is None:
                continue
            entry = {**summary, "dir": path.parent}
            if stage == "navigate":
                entry["curve"] = _read_curve(path.parent / "learning_curve.csv")
            runs.setdefault(stage, []).append(entry)
    return runs


def _h(value: Any) -> str:
    """``value`` as literal HTML text (also safe in a quoted attribute)."""
    return html.escape(str(value), quote=True)


def figure9(nav_runs: list[dict[str, Any]]):
    """Figure 9 over seeds (:func:`~navhrl.stages.navigate_figures.figure9_over_seeds`), the
    runs grouped by paradigm in the report's order."""
    groups: dict[str, list[list[dict[str, float]]]] = {}
    for run in nav_runs:
        if run["curve"]:
            groups.setdefault(run["paradigm"], []).append(run["curve"])
    return figure9_over_seeds({name: groups[name] for name in sorted(groups, key=paradigm_order)})


def _first_with(runs: dict[str, list[dict[str, Any]]], name: str) -> Path | None:
    for stage_runs in runs.values():
        for run in stage_runs:
            if (run["dir"] / name).is_file():
                return run["dir"] / name
    return None


def _table1_source(nav_runs: list[dict[str, Any]]) -> dict[str, Any] | None:
    hrl = [r for r in nav_runs if r["paradigm"].startswith("HRL")]
    hrl = [r for r in hrl if (r["dir"] / "table1.md").is_file()]
    preferred = [r for r in hrl if r["paradigm"] == "HRL-14"]
    return (preferred or hrl or [None])[0]


def _stage_metrics(runs: dict[str, list[dict[str, Any]]]) -> list[tuple[str, str]]:
    """Headline numbers of the earlier stages (the first run of each), as the stages word them."""
    out = []
    if runs.get("cells"):
        out += cells_headline(runs["cells"][0]["metrics"])
    if runs.get("maps"):
        out += maps_headline(runs["maps"][0]["metrics"])
    return out


def _html_table(header: Sequence[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{_h(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_h(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _markdown_table_to_rows(text: str) -> tuple[list[str], list[list[str]]]:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip().startswith("|")]
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    body = [c for c in cells[1:] if not all(set(x) <= set("-: ") for x in c)]
    return cells[0], body


CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 4px 8px; text-align: right; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1.5em 0; } img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.9em; }
"""


def _markdown_page(nav, rows, files, table1, t1, metrics, sources) -> str:
    md = ["# navhrl results", ""]
    md += [f"Runs aggregated: {len(nav)} navigation runs from {len(sources)} stage folders.", ""]
    if rows:
        md += ["## Table 2", "", table2_markdown(rows), "", md_text(ordering(rows)), ""]
    if "figure9.png" in files:
        md += ["## Figure 9", "", "![Figure 9](figure9.png)", ""]
    if table1:
        heading = f"## Table 1 ({md_text(t1['paradigm'])}, seed {md_text(t1.get('seed'))})"
        md += [heading, "", markdown_table(*_markdown_table_to_rows(table1)), ""]
    if metrics:
        md += (
            ["## Cells and maps", ""]
            + [f"- **{md_text(k)}**: {md_text(v)}" for k, v in metrics]
            + [""]
        )
    for name, caption in files.items():
        if name != "figure9.png":
            md += [f"### {md_text(caption)}", "", f"![{md_text(caption)}]({md_text(name)})", ""]

    return "\n".join(md)


def _html_page(nav, rows, files, table1, t1, metrics, sources) -> str:
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>navhrl results</title><link rel='icon' href='data:,'>",
        f"<style>{CSS}</style></head><body>",
        "<h1>navhrl results</h1>",
        f"<p>{len(nav)} navigation runs aggregated from {len(sources)} stage folders.</p>",
    ]
    if rows:
        parts += [
            "<h2>Table 2</h2>",
            _html_table(TABLE2_HEADER, [table2_cells(r) for r in rows]),
            "<p>Mean ± std over runs. Converged: runs whose evaluation reward settled within "
            "10% of its final plateau with a success rate of at least 90%. First validation: "
            "the first evaluation that reached the target from at least 90% of the 64 "
            "validation starts (runs that did / runs).</p>",
            f"<p>{_h(ordering(rows))}</p>",
        ]
    if table1:
        header, body = _markdown_table_to_rows(table1)
        parts += [
            f"<h2>Table 1 ({_h(t1['paradigm'])}, seed {_h(t1.get('seed'))})</h2>",
            _html_table(header, body),
        ]
    if metrics:
        parts.append("<h2>Cells and maps</h2><ul>")
        parts += [f"<li><b>{_h(k)}</b>: {_h(v)}</li>" for k, v in metrics]
        parts.append("</ul>")
    for name, caption in files.items():
        parts.append(
            f"<figure><img src='{_h(name)}' alt='{_h(caption)}'>"
            f"<figcaption>{_h(caption)}</figcaption></figure>"
        )
    parts.append("<h2>Sources</h2><ul>")
    parts += [f"<li><code>{_h(s)}</code></li>" for s in sources]
    parts.append("</ul></body></html>")
    return "\n".join(parts)


def build_report(folders: Sequence[str | Path], out: str | Path) -> dict[str, Any]:
    """Aggregate every run under ``folders`` into ``out/index.html`` (+ ``report.md``, tables,
    figures). Raises if there is nothing to report."""
    out = Path(out)
    runs = find_runs(folders)
    nav = [r for r in runs.get("navigate", []) if "paradigm" in r and "table2" in r]
    if not runs:
        raise ValueError(
            f"report: no run summaries (summary.json) under {[str(f) for f in folders]}; "
            "give the folder of a navhrl run or sweep: `navhrl report <folder>`"
        )
    out.mkdir(parents=True, exist_ok=True)
    rows = aggregate(nav)
    files: dict[str, str] = {}
    if nav:
        save_figure(figure9(nav), out / "figure9.png")
        files["figure9.png"] = "Figure 9: evaluation reward and success vs training episodes"
        atomic_write_text(out / "table2.md", table2_markdown(rows))
        atomic_write_text(out / "table2.csv", table2_csv(rows))
    for name, caption in STAGE_FIGURES.items():
        src = _first_with(runs, name)
        if src is not None:
            shutil.copyfile(src, out / name)
            files[name] = caption
    t1 = _table1_source(nav)
    table1 = (t1["dir"] / "table1.md").read_text() if t1 is not None else None
    metrics = _stage_metrics(runs)
    sources = sorted({str(r["dir"]) for stage in runs.values() for r in stage})

    page = {
        "nav": nav,
        "rows": rows,
        "files": files,
        "table1": table1,
        "t1": t1,
        "metrics": metrics,
        "sources": sources,
    }
    atomic_write_text(out / "report.md", _markdown_page(**page))
    atomic_write_text(out / "index.html", _html_page(**page))
    return {
        "stage": "report",
        "html": str(out / "index.html"),
        "markdown": str(out / "report.md"),
        "navigation_runs": len(nav),
        "table2": rows,
        "figures": list(files),
    }


def report_main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """``navhrl report <folder> [<folder> ...] [--out <folder>]``."""
    parser = argparse.ArgumentParser(
        prog="navhrl report",
        description="Aggregate navhrl runs (a run folder, a multirun sweep, ...) into one page.",
    )
    parser.add_argument("folders", nargs="+", type=Path, help="run or multirun folders")
    parser.add_argument("--out", type=Path, default=None, help="default: <first folder>/report")
    args = parser.parse_args(argv)
    out = args.out if args.out is not None else args.folders[0] / "report"
    result = build_report(args.folders, out)
    print(f"navhrl: report of {result['navigation_runs']} navigation runs: {result['html']}")
    return result
