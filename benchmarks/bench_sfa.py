"""Hierarchical SFA (RatLab's network): matmul floor, training cost, inference, peak memory.

    python -m benchmarks.bench_sfa [--frames 400] [--repeats 5]   (from the repo root)

Measures on this machine:

1. float64 ``X.T @ X`` rates (GFLOP/s) for the covariance shapes of the network (one chunk of
   ``chunk_size`` frames times all patch positions of a layer, input dims from its geometry),
   and float32 ``addmm`` rates for the forward matmuls the training passes make;
2. FLOPs per training frame as :meth:`HierarchicalSFA.fit` does them: for every layer both SFAs'
   ``cov`` and ``dcov`` (``2 n d^2`` each), plus the forward matmuls of the layers below, run
   once per pass (``_fit_layer`` makes two passes over the frames, the ICA one more over all
   layers). Floor ms/frame = sum over matmul kinds of FLOPs per frame / measured rate;
3. ``HierarchicalSFA(30).fit`` on ``--frames`` rendered frames (a phase-separated walk of one
   robot in the default world), ms/frame and measured / floor (goal <= 1.5); from the N and 2N
   runs also the marginal ms/frame and the implied fixed cost per fit (the eigh solves);
4. inference: ms/frame at a batch of 256, and ms for a single image;
5. peak RSS of training in a subprocess (``ru_maxrss`` of the child, via ``os.wait4``) for N
   and 2N frames; the peak at 18,000 frames is extrapolated linearly from the two (growing at
   least by the frames' own size, which this script holds in memory).

Goals (this 2-core machine): training within 1.5x of the floor, inference <= 0.5 ms/frame
batched and <= 2 ms single, peak <= 4 GiB when training on 18,000 frames. MDP's figures for the
same network on this machine type are kept in the JSON for comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from benchmarks.common import median_seconds, report
from navhrl.envs import PanoramaRenderer, PhaseSeparatedWalk, World
from navhrl.io import write_json
from navhrl.modules.hierarchical_sfa import HierarchicalSFA
from navhrl.modules.quadratic import QuadraticExpansion

OUTPUT_DIM = 30
TARGET_FRAMES = 18_000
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


# ------------------------------------------------------------------ FLOP model
def matmul_terms(model: HierarchicalSFA) -> list[dict[str, Any]]:
    """Every matmul kind of ``fit`` with its shape and how often it runs per training frame.

    ``kind="cov"``: float64 ``X.T @ X`` of ``X [rows, d]`` (``cov`` and ``dcov``: 2 per frame
    and position); ``kind="fwd"``: float32 ``addmm`` ``[rows, d] @ [d, out]``. ``rows`` is one
    chunk (``chunk_size`` frames) times the layer's positions; FLOPs are per frame.
    """
    n_layers = len(model.layers)
    fwd_runs = {(j, k): 0 for j in range(n_layers) for k in (1, 2)}
    for i in range(n_layers):  # _fit_layer(i): two passes through _chunks(seqs, i)
        for second in (False, True):
            for j in range(i):
                fwd_runs[j, 1] += 1
                fwd_runs[j, 2] += 1
            if second:  # layer i's own sfa1 feeds the expansion for sfa2
                fwd_runs[i, 1] += 1
    if model.ica is not None:  # one more pass through all layers for the ICA input
        for j in range(n_layers):
            fwd_runs[j, 1] += 1
            fwd_runs[j, 2] += 1
    terms = []
    for j, geo in enumerate(model.geometry):
        pos = geo.spec.grid[0] * geo.spec.grid[1]
        rows = model.chunk_size * pos
        s, o = geo.spec.sfa_dim, geo.output_dim
        e = QuadraticExpansion.output_dim_for(s)
        for k, d, out in ((1, geo.patch_dim, s), (2, e, o)):
            name = f"L{j + 1} sfa{k}"
            terms.append(
                {
                    "name": name,
                    "kind": "cov",
                    "rows": rows,
                    "d": d,
                    "out": None,
                    "per_frame": 2,
                    "flops": 2 * 2 * pos * d * d,
                }
            )
            runs = fwd_runs[j, k]
            terms.append(
                {
                    "name": name,
                    "kind": "fwd",
                    "rows": rows,
                    "d": d,
                    "out": out,
                    "transposed": k == 2,
                    "per_frame": runs,
                    "flops": runs * 2 * pos * d * out,
                }
            )
    return [t for t in terms if t["flops"] > 0]


def matmul_rate(term: dict[str, Any], repeats: int) -> float:
    """GFLOP/s of one matmul of ``term``'s shape (median of ``repeats``)."""
    gen = torch.Generator().manual_seed(0)
    rows, d = term["rows"], term["d"]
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

    return flops / median_seconds(fn, repeats, warmup=1) / 1e9


# ------------------------------------------------------------- training child
def child(n: int, state_path: str | None) -> None:
    frames = make_frames(n)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = HierarchicalSFA(OUTPUT_DIM)
    start = time.perf_counter()
    model.fit(frames)
    fit_s = time.perf_counter() - start
    if state_path:
        torch.save(model.state_dict(), state_path)
    print(json.dumps({"frames": n, "fit_s": fit_s, "rss_before_fit_kib": rss_before}))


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
def row(what: str, value: float, unit: str, goal: str = "", **extra: Any) -> dict[str, Any]:
    return {"what": what, "value": float(value), "unit": unit, "goal": goal, **extra}


def main() -> None:  # noqa: C901 - one linear report
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--frames",
        type=int,
        default=400,
        help="training frames N (also 2N); the network needs >= ~200",
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--_child", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--_state", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._child is not None:
        child(args._child, args._state)
        return
    if args.frames < 2:
        parser.error("--frames must be at least 2 (SFA needs time differences)")
    rows: list[dict[str, Any]] = []

    # 5 (and 3): training in subprocesses first, so the parent's own memory does not matter
    with tempfile.TemporaryDirectory() as tmp:
        state_path = str(Path(tmp) / "sfa.pt")
        runs = [run_child(args.frames, state_path)]
        if args.frames < TARGET_FRAMES:
            runs.append(run_child(2 * args.frames, None))
        model = HierarchicalSFA(OUTPUT_DIM)
        model.load_state_dict(torch.load(state_path))

    # 1, 2: matmul rates and the floor
    terms = matmul_terms(model)
    rates: dict[tuple, float] = {}
    for t in terms:
        key = (t["kind"], t["rows"], t["d"], t["out"], t.get("transposed"))
        if key not in rates:
            rates[key] = matmul_rate(t, args.repeats)
            if t["kind"] == "cov":
                what = f"f64 X.T@X [{t['rows']}x{t['d']}] ({t['name']})"
            else:
                what = f"f32 addmm [{t['rows']}x{t['d']}]@[{t['d']}x{t['out']}] ({t['name']})"
            rows.append(row(what, rates[key], "GFLOP/s"))
        t["rate_gflops"] = rates[key]
        t["ms_per_frame"] = t["flops"] / (rates[key] * 1e9) * 1e3
    cov_flops = sum(t["flops"] for t in terms if t["kind"] == "cov")
    fwd_flops = sum(t["flops"] for t in terms if t["kind"] == "fwd")
    floor_ms = sum(t["ms_per_frame"] for t in terms)
    rows.append(row("cov+dcov FLOPs per frame (all SFAs)", cov_flops / 1e9, "GFLOP"))
    rows.append(row("forward FLOPs per frame (fit passes)", fwd_flops / 1e9, "GFLOP"))
    rows.append(row("floor: train (sum FLOPs/rate)", floor_ms, "ms/frame"))

    # 3: measured training cost
    for r in runs:
        r["ms_per_frame"] = r["fit_s"] / r["frames"] * 1e3
        rows.append(
            row(
                f"train HierarchicalSFA({OUTPUT_DIM}).fit, {r['frames']} frames",
                r["ms_per_frame"],
                "ms/frame",
                f"<= {GOALS['train_over_floor']}x floor",
            )
        )
    train_ms = runs[0]["ms_per_frame"]
    over = GOALS["train_over_floor"]
    rows.append(row("measured / floor", train_ms / floor_ms, "x", f"<= {over}"))
    marginal = None
    if len(runs) == 2:  # fit_s = fixed + frames * marginal: separates the solves (eigh etc.)
        n1, n2 = runs[0]["frames"], runs[1]["frames"]
        marginal = (runs[1]["fit_s"] - runs[0]["fit_s"]) / (n2 - n1) * 1e3
        fixed_s = runs[0]["fit_s"] - n1 * marginal / 1e3
        rows.append(row(f"train marginal cost ({n1} -> {n2} frames)", marginal, "ms/frame"))
        rows.append(row("train fixed cost per fit (solves, ICA; implied)", fixed_s, "s"))
        rows.append(row("marginal / floor", marginal / floor_ms, "x", f"<= {over}"))
    rows.append(row("MDP train / measured (speed-up)", MDP["train_ms_per_frame"] / train_ms, "x"))

    # 4: inference
    batch = make_frames(INFER_BATCH, seed=1)
    single = batch[0]
    batched_ms = median_seconds(lambda: model(batch), args.repeats, warmup=1) * 1e3 / INFER_BATCH
    single_ms = median_seconds(lambda: model(single), max(args.repeats, 20), warmup=3) * 1e3
    rows.append(
        row(
            f"inference, batch {INFER_BATCH}",
            batched_ms,
            "ms/frame",
            f"<= {GOALS['batched_ms_per_frame']}",
        )
    )
    rows.append(row("inference, single image", single_ms, "ms", f"<= {GOALS['single_image_ms']}"))
    rows.append(row("MDP batched / ours (speed-up)", MDP["batched_ms_per_frame"] / batched_ms, "x"))
    rows.append(row("MDP single / ours (speed-up)", MDP["single_image_ms"] / single_ms, "x"))

    # 5: memory
    for r in runs:
        r["peak_mib"] = r["peak_kib"] / 1024
        r["before_fit_mib"] = r["rss_before_fit_kib"] / 1024
        rows.append(row(f"peak RSS training {r['frames']} frames", r["peak_mib"], "MiB"))
        rows.append(
            row(
                f"  of which before fit (frames rendered), {r['frames']}",
                r["before_fit_mib"],
                "MiB",
            )
        )
    goal_mem = f"<= {GOALS['peak_mib_at_18000']:.0f}"
    if len(runs) == 2:
        (a, b) = runs
        measured = (b["peak_mib"] - a["peak_mib"]) / (b["frames"] - a["frames"])
        # the frames themselves are held in memory by this script: the peak grows at least by
        # their size (a flat or falling measured peak is allocator noise around a fixed cost)
        slope = max(measured, FRAME_MIB)
        peak_target = a["peak_mib"] + slope * (TARGET_FRAMES - a["frames"])
        rows.append(row("peak growth per 1000 frames (measured)", measured * 1000, "MiB"))
        how = (
            f"extrapolated linearly from {a['frames']} and {b['frames']} frames, growth at "
            f"least the frames' own {FRAME_MIB * 1000:.1f} MiB per 1000"
        )
        rows.append(
            row(
                f"peak at {TARGET_FRAMES} frames ({how})",
                peak_target,
                "MiB",
                goal_mem,
                extrapolated=True,
            )
        )
    else:
        peak_target, how = runs[0]["peak_mib"], f"measured at {runs[0]['frames']} frames"
        rows.append(
            row(
                f"peak at {args.frames} frames (measured)",
                peak_target,
                "MiB",
                goal_mem,
                extrapolated=False,
            )
        )
    for key, value in MDP.items():
        unit = "ms/frame" if key.endswith("per_frame") else "ms"
        rows.append(row(f"MDP reference: {key}", value, unit))

    path = report("sfa", rows, ["what", "value", "unit", "goal"])
    data = json.loads(path.read_text())
    data.update(
        {
            "args": vars(args) | {"threads": torch.get_num_threads()},
            "mdp_reference": MDP,
            "goals": GOALS,
            "floor_model": {
                "formula": "floor_ms = sum_k flops_per_frame_k / rate_k; cov/dcov: 2*P*d^2 each "
                "per frame (f64 X.T@X), forward: runs*2*P*d*out (f32 addmm), runs counted from "
                "fit's passes (2 per layer through the layers below, 1 more for the ICA)",
                "terms": terms,
                "floor_ms_per_frame": floor_ms,
                "marginal_ms_per_frame": marginal,
            },
            "training_runs": runs,
            "peak_mib_at_18000": {"value": peak_target, "how": how},
        }
    )
    write_json(path, data)


if __name__ == "__main__":
    main()
