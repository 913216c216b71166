"""Rendering throughput: panoramas per second at B = 1, 16, 256, and RatLabEnv steps per second.

    python -m benchmarks.bench_render [--device cpu] [--repeats 15]

Goals (issue 2, this 2-core machine): >= 10,000 frames/s at B = 256, >= 1,000 frames/s at B = 1.
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict

from benchmarks.common import median_seconds, report
from navhrl.envs import PanoramaRenderer, RatLabEnv, World


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 256])
    args = parser.parse_args()
    world = World("two_boxes", device=args.device)
    rows = []
    renderer = PanoramaRenderer(world)
    for batch in args.batches:
        gen = torch.Generator().manual_seed(batch)
        pos = world.sample_free(batch, 1.0, gen)
        heading = (torch.rand(batch, generator=gen) * 2 - 1) * 3.1416
        sync = torch.cuda.synchronize if pos.is_cuda else (lambda: None)

        def render(pos=pos, heading=heading, renderer=renderer, sync=sync):
            renderer.render(pos, heading)
            sync()

        sec = median_seconds(render, args.repeats)
        rows.append({"what": "PanoramaRenderer.render", "B": batch, "median_ms": sec * 1e3,
                     "frames_per_s": batch / sec})  # fmt: skip
    for batch in args.batches:
        env = RatLabEnv(batch_size=batch, device=args.device)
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

        sec = median_seconds(step, args.repeats)
        rows.append({"what": "RatLabEnv.step", "B": batch, "median_ms": sec * 1e3,
                     "frames_per_s": batch / sec})  # fmt: skip
    report("render", rows, ["what", "B", "median_ms", "frames_per_s"])


if __name__ == "__main__":
    main()
