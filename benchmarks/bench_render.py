"""Rendering throughput: panoramas per second at B = 1, 16, 256, and RatLabEnv steps per second.

    python -m benchmarks.bench_render [--device cpu] [--repeats 15] [--threads N]
    python -m benchmarks.bench_render --compare /tmp/renderer_old.py [--repeats 21]

``--compare`` times another renderer module (e.g. ``git show main:navhrl/envs/renderer.py >
/tmp/renderer_old.py``) side by side with the current one: alternating calls in one process, so
that both see the same load on a shared machine; the table gives both medians and their ratio.

Goals (issue 2, this 2-core machine): >= 10,000 frames/s at B = 256, >= 1,000 frames/s at B = 1.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from benchmarks.common import median_seconds, report
from navhrl.envs import PanoramaRenderer, RatLabEnv, World


def load_renderer_class(path: str) -> type:
    """``PanoramaRenderer`` of the Python file at ``path`` (a baseline version of the renderer)."""
    spec = importlib.util.spec_from_file_location(f"baseline_{Path(path).stem}", path)
    if spec is None or spec.loader is None:
        raise ValueError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.PanoramaRenderer


def interleaved_medians(fns: list[Callable[[], Any]], repeats: int, warmup: int = 3) -> list[float]:
    """Median wall-clock seconds of each of ``fns``, called in turn ``repeats`` times."""
    times: list[list[float]] = [[] for _ in fns]
    for i in range(warmup + repeats):
        for fn, t in zip(fns, times, strict=True):
            start = time.perf_counter()
            fn()
            if i >= warmup:
                t.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def render_rows(
    world: World, renderers: dict[str, Any], batches: list[int], repeats: int
) -> list[dict[str, Any]]:
    """Frames/s of each renderer (interleaved) at each batch size; ratio to the first one."""
    rows = []
    for batch in batches:
        gen = torch.Generator().manual_seed(batch)
        pos = world.sample_free(batch, 1.0, gen)
        heading = (torch.rand(batch, generator=gen) * 2 - 1) * 3.1416
        sync = torch.cuda.synchronize if pos.is_cuda else (lambda: None)

        def render(renderer: Any, pos=pos, heading=heading, sync=sync) -> None:
            renderer.render(pos, heading)
            sync()

        fns = [lambda r=r: render(r) for r in renderers.values()]
        secs = interleaved_medians(fns, repeats)
        for name, sec in zip(renderers, secs, strict=True):
            row = {"what": f"{name}.render", "B": batch, "median_ms": sec * 1e3,
                   "frames_per_s": batch / sec}  # fmt: skip
            rows.append(row | ({"speedup": secs[0] / sec} if len(secs) > 1 else {}))
    return rows


def env_rows(device: str, batches: list[int], repeats: int) -> list[dict[str, Any]]:
    """Steps/s (robot-steps, one frame each) of RatLabEnv at each batch size."""
    rows = []
    for batch in batches:
        env = RatLabEnv(batch_size=batch, device=device)
        td = env.reset()
        actions = torch.randint(0, 8, (64, batch), generator=torch.Generator().manual_seed(0))
        state = {"td": td, "i": 0}

        def step(env=env, actions=actions, state=state):
            a = actions[state["i"] % len(actions)]
            state["i"] += 1
            out = env.step(state["td"].set("action", a))
            nxt = out["next"]
            done = nxt["done"]
            if done.any():
                nxt = env.reset(TensorDict(_reset=done, batch_size=env.batch_size).update(nxt))
            state["td"] = nxt.exclude("reward", "done", "terminated", "truncated")

        sec = median_seconds(step, repeats)
        rows.append({"what": "RatLabEnv.step", "B": batch, "median_ms": sec * 1e3,
                     "frames_per_s": batch / sec})  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 256])
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    parser.add_argument(
        "--compare", metavar="PATH", help="renderer file to time side by side, as the baseline"
    )
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    world = World("two_boxes", device=args.device)
    renderers: dict[str, Any] = {}
    if args.compare:
        renderers["baseline"] = load_renderer_class(args.compare)(world)
    renderers["PanoramaRenderer"] = PanoramaRenderer(world)
    rows = render_rows(world, renderers, args.batches, args.repeats)
    columns = ["what", "B", "median_ms", "frames_per_s"]
    if args.compare:
        report("render_compare", rows, [*columns, "speedup"])
        return
    rows += env_rows(args.device, args.batches, args.repeats)
    report("render", rows, columns)


if __name__ == "__main__":
    main()
