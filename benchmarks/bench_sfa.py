"""Hierarchical SFA (RatLab's network): matmul floor, training cost, inference, peak memory.

    python -m benchmarks.bench_sfa [--frames 400] [--frames2 2N] [--repeats 5]   (repo root)

Every time is reported twice: wall clock (the issue's measure) and the process's CPU time
(``time.process_time``; on a shared machine, where other jobs take part of the cores, it is
far less noisy). Measures on this machine:

1. float64 ``X.T @ X`` rates (GFLOP/s) for the covariance shapes of the network (input dims
   from its geometry; rows: one chunk of ``chunk_size`` frames times all patch positions of a
   layer, and the cache-sized time slices ``SFA.partial_fit`` actually multiplies; the faster
   of the two is used), and float32 ``addmm`` rates for the forward matmuls of the fit;
2. the floor, in ms per training frame: for every layer both SFAs' ``cov`` and ``dcov`` as
   full products (``2 n d^2`` FLOPs each, what issue 3 counts) plus the forward matmuls
   :meth:`HierarchicalSFA.fit` must run (each layer's two SFAs once per frame when layer
   outputs are kept, ``cache_outputs``), each at its measured rate. The floor is per frame:
   it does **not** include the eigendecompositions (a fixed cost per fit, independent of the
   number of frames). ``SFA`` multiplies only the upper-triangle blocks of each Gram matrix,
   fewer FLOPs than the floor counts; that count is printed too;
3. ``HierarchicalSFA(30).fit`` on ``N = --frames`` and ``--frames2`` (default ``2N``) rendered
   frames (a phase-separated walk of one robot in the default world), each in a fresh child
   process: ms/frame at both, and from the two the marginal cost per frame and the implied
   fixed cost per fit (eigendecompositions, ICA: ``fit = fixed + frames * marginal``). The
   goal is checked at the paper's 8000 frames per network: ``fixed / 8000 + marginal``;
4. inference: ms/frame at a batch of 256, and ms for a single image;
5. peak RSS of training in the child (``ru_maxrss``, via ``os.wait4``) at both frame counts;
   the peak at 18,000 frames is extrapolated linearly from the two (growing at least by the
   frames' own size plus the kept layer outputs, both of which grow with the frames).

Goals: training within 1.5x of the floor, inference <= 0.5 ms/frame batched and <= 2 ms
single, peak <= 4 GiB when training on 18,000 frames. MDP's figures for the same network on
this machine type are kept in the JSON for comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from benchmarks.common import report
from navhrl.envs import PanoramaRenderer, PhaseSeparatedWalk, World
from navhrl.io import write_json
from navhrl.modules.hierarchical_sfa import HierarchicalSFA
from navhrl.modules.quadratic import QuadraticExpansion
from navhrl.modules.sfa import gram_block_edges, slice_steps

OUTPUT_DIM = 30
TARGET_FRAMES = 18_000
PAPER_FRAMES = 8_000  # frames per network in the paper: where the training goal is checked
FRAME_MIB = 40 * 320 * 3 / 2**20  # one uint8 panorama
INFER_BATCH = 256
MDP = {  # MDP on this machine type (quoted by the issue)
    "train_ms_per_frame": 60.0,
    "single_image_ms": 2.0,
    "batched_ms_per_frame": 5.5,
}
GOALS = {
    "train_over_floor": 1.5,
    "batched_ms_per_frame": 0.5,
    "single_image_ms": 2.0,
    "peak_mib_at_18000": 4096.0,
}
ROOT = Path(__file__).resolve().parents[1]


def make_frames(n: int, seed: int = 0, batch: int = 256) -> torch.Tensor:
    """``[n, 40, 320, 3]`` uint8 panoramas along a phase-separated walk of one robot."""
    world = World()
    gen = torch.Generator().manual_seed(seed)
    walk = PhaseSeparatedWalk(world, world.sample_free(1, 5.5, gen), torch.zeros(1), gen)
    poses = []
    for _ in range(n):
        pos, heading, _ = walk.step()
        poses.append(torch.cat([pos, heading[:, None]], -1))
    pose = torch.cat(poses)
    renderer = PanoramaRenderer(world)
    return torch.cat([renderer.render(c[:, :2], c[:, 2]) for c in pose.split(batch)])


# ------------------------------------------------------------------ timing
def median_times(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> tuple[float, float]:
    """Median (wall, CPU) seconds of ``fn()`` over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return statistics.median(wall), statistics.median(cpu)


# ------------------------------------------------------------------ FLOP model
def forward_runs(model: HierarchicalSFA) -> dict[tuple[int, int], int]:
    """How often ``fit`` applies SFA ``k`` of layer ``j`` to each frame (passes of ``fit``)."""
    n_layers = len(model.layers)
    runs = {(j, k): 0 for j in range(n_layers) for k in (1, 2)}
    for i in range(n_layers):
        if model.cache_outputs:  # layer i's second pass, then its outputs are computed once
            runs[i, 1] += 2
            runs[i, 2] += 1
            continue
        for second in (False, True):  # _fit_layer(i): two passes through the layers below
            for j in range(i):
                runs[j, 1] += 1
                runs[j, 2] += 1
            if second:  # layer i's own sfa1 feeds the expansion for sfa2
                runs[i, 1] += 1
    if model.ica is not None and not model.cache_outputs:  # one more pass for the ICA input
        for j in range(n_layers):
            runs[j, 1] += 1
            runs[j, 2] += 1
    return runs


def gram_flops_done(rows: int, d: int) -> int:
    """FLOPs of ``add_gram`` on ``[rows, d]``: upper-triangle column blocks only."""
    edges = gram_block_edges(d)
    blocks = zip(edges[:-1], edges[1:], strict=True)
    return sum(2 * rows * (hi - lo) * (d - lo) for lo, hi in blocks)


def matmul_terms(model: HierarchicalSFA) -> list[dict[str, Any]]:
    """Every matmul kind of ``fit`` with its shape and how often it runs per training frame.

    ``kind="cov"``: float64 ``X.T @ X`` of ``X [rows, d]`` (``cov`` and ``dcov``: 2 per frame
    and position), ``rows`` one chunk (``chunk_size`` frames times the layer's positions) and
    ``slice_rows`` one time slice of ``SFA.partial_fit``; ``kind="fwd"``: float32 ``addmm``
    ``[rows, d] @ [d, out]``. FLOPs are per frame (``flops``: full products, the floor;
    ``flops_done``: what ``add_gram`` multiplies).
    """
    runs = forward_runs(model)
    terms = []
    for j, geo in enumerate(model.geometry):
        pos = geo.spec.grid[0] * geo.spec.grid[1]
        rows = model.chunk_size * pos
        s, o = geo.spec.sfa_dim, geo.output_dim
        e = QuadraticExpansion.output_dim_for(s)
        for k, d, out in ((1, geo.patch_dim, s), (2, e, o)):
            name = f"L{j + 1} sfa{k}"
            slice_rows = min(model.chunk_size, slice_steps(pos, d)) * pos
            terms.append(
                {
                    "name": name,
                    "kind": "cov",
                    "rows": rows,
                    "slice_rows": slice_rows,
                    "d": d,
                    "out": None,
                    "per_frame": 2,
                    "flops": 2 * 2 * pos * d * d,
                    "flops_done": 2 * gram_flops_done(pos, d),
                }
            )
            terms.append(
                {
                    "name": name,
                    "kind": "fwd",
                    "rows": rows,
                    "d": d,
                    "out": out,
                    "transposed": k == 2,
                    "per_frame": runs[j, k],
                    "flops": runs[j, k] * 2 * pos * d * out,
                }
            )
    return [t for t in terms if t["flops"] > 0]


def matmul_rate(term: dict[str, Any], rows: int, repeats: int) -> tuple[float, float]:
    """(wall, CPU) GFLOP/s of one matmul of ``term``'s shape with ``rows`` rows (medians)."""
    gen = torch.Generator().manual_seed(0)
    d = term["d"]
    if term["kind"] == "cov":
        x = torch.randn(rows, d, generator=gen, dtype=torch.float64)
        flops = 2 * rows * d * d

        def fn() -> torch.Tensor:
            return x.T @ x
    else:
        out = term["out"]
        # the quadratic expansion hands sfa2 a transposed (feature-major) view
        shape = (d, rows) if term["transposed"] else (rows, d)
        x = torch.randn(*shape, generator=gen)
        x = x.T if term["transposed"] else x
        w, b = torch.randn(d, out, generator=gen), torch.randn(out, generator=gen)
        flops = 2 * rows * d * out

        def fn() -> torch.Tensor:
            return torch.addmm(b, x, w)

    wall, cpu = median_times(fn, repeats)
    return flops / wall / 1e9, flops / cpu / 1e9


# ------------------------------------------------------------- training child
def child(n: int, state_path: str | None) -> None:
    frames = make_frames(n)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = HierarchicalSFA(OUTPUT_DIM)
    start, cpu_start = time.perf_counter(), time.process_time()
    model.fit(frames)
    fit_cpu_s = time.process_time() - cpu_start
    fit_s = time.perf_counter() - start
    if state_path:
        torch.save(model.state_dict(), state_path)
    result = {"frames": n, "fit_s": fit_s, "fit_cpu_s": fit_cpu_s, "rss_before_fit_kib": rss_before}
    print(json.dumps(result))


def run_child(n: int, state_path: str | None) -> dict[str, Any]:
    """Train on ``n`` frames in a fresh interpreter; add its peak RSS (``ru_maxrss``, KiB)."""
    cmd = [sys.executable, "-m", "benchmarks.bench_sfa", "--_child", str(n)]
    if state_path:
        cmd += ["--_state", state_path]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    out = proc.stdout.read()
    proc.stdout.close()
    _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(
            f"training child ({n} frames) failed with exit code {proc.returncode} "
            "(too few frames for the network's ranks? try more --frames)"
        )
    result = json.loads(out.strip().splitlines()[-1])
    result["peak_kib"] = usage.ru_maxrss
    return result


# ----------------------------------------------------------------------- main
def row(
    what: str, value: float, unit: str, goal: str = "", cpu: float | None = None, **extra: Any
) -> dict[str, Any]:
    """A table row: ``value`` from wall-clock times, ``cpu`` from CPU times (if measured)."""
    cpu = None if cpu is None else float(cpu)
    return {"what": what, "value": float(value), "cpu": cpu, "unit": unit, "goal": goal, **extra}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--frames",
        type=int,
        default=400,
        help="training frames N; the network needs >= ~200",
    )
    parser.add_argument(
        "--frames2", type=int, default=None, help="second frame count (default 2N; 0: none)"
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--_child", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--_state", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._child is None and args.frames < 2:
        parser.error("--frames must be at least 2 (SFA needs time differences)")
    if args.frames2 is None:
        args.frames2 = 2 * args.frames if args.frames < TARGET_FRAMES else 0
    return args


def floor_rows(model: HierarchicalSFA, repeats: int) -> tuple[list[dict], list[dict], float, float]:
    """Measure the matmul rates; return (table rows, terms, floor wall, floor CPU) in ms/frame."""
    rows: list[dict[str, Any]] = []
    terms = matmul_terms(model)
    rates: dict[tuple, tuple[float, float]] = {}
    for t in terms:
        shapes = [t["rows"]] + ([t["slice_rows"]] if t["kind"] == "cov" else [])
        for n_rows in dict.fromkeys(shapes):
            key = (t["kind"], n_rows, t["d"], t["out"], t.get("transposed"))
            if key not in rates:
                rates[key] = matmul_rate(t, n_rows, repeats)
                if t["kind"] == "cov":
                    what = f"f64 X.T@X [{n_rows}x{t['d']}] ({t['name']})"
                else:
                    what = f"f32 addmm [{n_rows}x{t['d']}]@[{t['d']}x{t['out']}] ({t['name']})"
                rows.append(row(what, rates[key][0], "GFLOP/s", cpu=rates[key][1]))
        best = [rates[(t["kind"], n, t["d"], t["out"], t.get("transposed"))] for n in shapes]
        t["rate_gflops"] = max(r[0] for r in best)  # the faster shape: the lower floor
        t["rate_gflops_cpu"] = max(r[1] for r in best)
        t["ms_per_frame"] = t["flops"] / (t["rate_gflops"] * 1e9) * 1e3
        t["ms_per_frame_cpu"] = t["flops"] / (t["rate_gflops_cpu"] * 1e9) * 1e3
    cov = [t for t in terms if t["kind"] == "cov"]
    rows.append(
        row(
            "cov+dcov FLOPs per frame, full products (floor)",
            sum(t["flops"] for t in cov) / 1e9,
            "GFLOP",
        )
    )
    done = sum(t["flops_done"] for t in cov) / 1e9
    rows.append(row("cov+dcov FLOPs per frame multiplied (upper-triangle blocks)", done, "GFLOP"))
    fwd = sum(t["flops"] for t in terms if t["kind"] == "fwd") / 1e9
    rows.append(row("forward FLOPs per frame (fit's passes)", fwd, "GFLOP"))
    floor = sum(t["ms_per_frame"] for t in terms)
    floor_cpu = sum(t["ms_per_frame_cpu"] for t in terms)
    what = "floor: train per frame (sum FLOPs/rate; excludes the eigendecompositions)"
    rows.append(row(what, floor, "ms/frame", cpu=floor_cpu))
    return rows, terms, floor, floor_cpu


def training_rows(runs: list[dict], floor: float, floor_cpu: float) -> tuple[list[dict], Any]:
    """Per-frame training cost at the measured frame counts, marginal + fixed, at 8000."""
    rows, over = [], GOALS["train_over_floor"]
    for r in runs:
        r["ms_per_frame"] = r["fit_s"] / r["frames"] * 1e3
        r["ms_per_frame_cpu"] = r["fit_cpu_s"] / r["frames"] * 1e3
        what = f"train HierarchicalSFA({OUTPUT_DIM}).fit, {r['frames']} frames (incl. fixed)"
        rows.append(row(what, r["ms_per_frame"], "ms/frame", cpu=r["ms_per_frame_cpu"]))
        what = f"  measured / floor at {r['frames']} frames"
        rows.append(
            row(what, r["ms_per_frame"] / floor, "x", cpu=r["ms_per_frame_cpu"] / floor_cpu)
        )
    if len(runs) < 2:
        return rows, None
    (a, b), fit = runs, {}
    for key, suffix in (("fit_s", ""), ("fit_cpu_s", "_cpu")):
        marginal = (b[key] - a[key]) / (b["frames"] - a["frames"]) * 1e3
        fit["marginal" + suffix] = marginal
        fit["fixed_s" + suffix] = a[key] - a["frames"] * marginal / 1e3
        fit["at_paper" + suffix] = fit["fixed_s" + suffix] / PAPER_FRAMES * 1e3 + marginal
    n1, n2 = a["frames"], b["frames"]
    rows.append(
        row(
            f"train marginal cost ({n1} -> {n2} frames)",
            fit["marginal"],
            "ms/frame",
            cpu=fit["marginal_cpu"],
        )
    )
    what = "train fixed cost per fit (eigendecompositions, ICA; implied)"
    rows.append(row(what, fit["fixed_s"], "s", cpu=fit["fixed_s_cpu"]))
    what = "marginal / floor"
    rows.append(
        row(what, fit["marginal"] / floor, "x", f"<= {over}", cpu=fit["marginal_cpu"] / floor_cpu)
    )
    what = f"train at {PAPER_FRAMES} frames (fixed / {PAPER_FRAMES} + marginal)"
    rows.append(row(what, fit["at_paper"], "ms/frame", cpu=fit["at_paper_cpu"]))
    what = "  / floor (the goal; the floor excludes the eigendecompositions)"
    ratio, ratio_cpu = fit["at_paper"] / floor, fit["at_paper_cpu"] / floor_cpu
    rows.append(row(what, ratio, "x", f"<= {over}", cpu=ratio_cpu))
    what = f"MDP train / ours at {PAPER_FRAMES} frames (speed-up)"
    rows.append(row(what, MDP["train_ms_per_frame"] / fit["at_paper"], "x"))
    return rows, fit


def inference_rows(model: HierarchicalSFA, repeats: int) -> list[dict[str, Any]]:
    batch = make_frames(INFER_BATCH, seed=1)
    single = batch[0]
    batched = [t * 1e3 / INFER_BATCH for t in median_times(lambda: model(batch), repeats)]
    one = [t * 1e3 for t in median_times(lambda: model(single), max(repeats, 20), warmup=3)]
    goal_b, goal_s = GOALS["batched_ms_per_frame"], GOALS["single_image_ms"]
    return [
        row(f"inference, batch {INFER_BATCH}", batched[0], "ms/frame", f"<= {goal_b}", batched[1]),
        row("inference, single image", one[0], "ms", f"<= {goal_s}", one[1]),
        row("MDP batched / ours (speed-up)", MDP["batched_ms_per_frame"] / batched[0], "x"),
        row("MDP single / ours (speed-up)", MDP["single_image_ms"] / one[0], "x"),
    ]


def memory_rows(runs: list[dict], model: HierarchicalSFA) -> tuple[list[dict], float, str]:
    rows = []
    for r in runs:
        r["peak_mib"] = r["peak_kib"] / 1024
        r["before_fit_mib"] = r["rss_before_fit_kib"] / 1024
        rows.append(row(f"peak RSS training {r['frames']} frames", r["peak_mib"], "MiB"))
        what = f"  of which before fit (frames rendered), {r['frames']}"
        rows.append(row(what, r["before_fit_mib"], "MiB"))
    goal_mem = f"<= {GOALS['peak_mib_at_18000']:.0f}"
    if len(runs) < 2:
        peak, how = runs[0]["peak_mib"], f"measured at {runs[0]['frames']} frames"
        what = f"peak at {runs[0]['frames']} frames (measured)"
        rows.append(row(what, peak, "MiB", goal_mem, extrapolated=False))
        return rows, peak, how
    a, b = runs
    measured = (b["peak_mib"] - a["peak_mib"]) / (b["frames"] - a["frames"])
    # What certainly grows with the frames: the frames (held by this script) and the kept
    # layer outputs (float32, the largest layer's; a flat or falling measured peak is
    # allocator noise around a fixed cost).
    kept = 0.0
    if model.cache_outputs:
        kept = max(math.prod(shape) for shape in model.layer_shapes()) * 4 / 2**20
    slope = max(measured, FRAME_MIB + kept)
    peak = a["peak_mib"] + slope * (TARGET_FRAMES - a["frames"])
    rows.append(row("peak growth per 1000 frames (measured)", measured * 1000, "MiB"))
    how = (
        f"extrapolated linearly from {a['frames']} and {b['frames']} frames, growth at least "
        f"the frames' own {FRAME_MIB * 1000:.1f} + kept layer outputs {kept * 1000:.1f} "
        "MiB per 1000"
    )
    what = f"peak at {TARGET_FRAMES} frames ({how})"
    rows.append(row(what, peak, "MiB", goal_mem, extrapolated=True))
    return rows, peak, how


def main() -> None:
    args = parse_args()
    if args._child is not None:
        child(args._child, args._state)
        return
    # 5 (and 3): training in subprocesses first, so the parent's own memory does not matter
    with tempfile.TemporaryDirectory() as tmp:
        state_path = str(Path(tmp) / "sfa.pt")
        runs = [run_child(args.frames, state_path)]
        if args.frames2:
            runs.append(run_child(args.frames2, None))
        model = HierarchicalSFA(OUTPUT_DIM)
        model.load_state_dict(torch.load(state_path))

    rows, terms, floor, floor_cpu = floor_rows(model, args.repeats)  # 1, 2
    train, fit = training_rows(runs, floor, floor_cpu)  # 3
    rows += train
    rows += inference_rows(model, args.repeats)  # 4
    mem, peak, how = memory_rows(runs, model)  # 5
    rows += mem
    for key, value in MDP.items():
        unit = "ms/frame" if key.endswith("per_frame") else "ms"
        rows.append(row(f"MDP reference: {key}", value, unit))

    path = report("sfa", rows, ["what", "value", "cpu", "unit", "goal"])
    data = json.loads(path.read_text())
    data.update(
        {
            "args": vars(args) | {"threads": torch.get_num_threads()},
            "columns": {"value": "from wall-clock times", "cpu": "from process CPU times"},
            "mdp_reference": MDP,
            "goals": GOALS,
            "floor_model": {
                "formula": "floor_ms = sum_k flops_per_frame_k / rate_k; cov/dcov: 2*P*d^2 each "
                "per frame (f64 X.T@X, full product, at the faster of the chunk and slice "
                "shapes), forward: runs*2*P*d*out (f32 addmm), runs counted from fit's "
                "passes; excludes the eigendecompositions (fixed cost per fit)",
                "terms": terms,
                "floor_ms_per_frame": floor,
                "floor_ms_per_frame_cpu": floor_cpu,
            },
            "training_fit": fit,
            "paper_frames": PAPER_FRAMES,
            "training_runs": runs,
            "peak_mib_at_18000": {"value": peak, "how": how},
        }
    )
    write_json(path, data)


if __name__ == "__main__":
    main()
