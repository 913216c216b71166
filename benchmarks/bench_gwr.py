"""Benchmark the GWR map (navhrl.modules.gwr): fitting speed and lookup latency on CPU.

Fitting: samples per second of one epoch over place-cell-like data (Gaussian tuning curves of a
random walk in a 60 x 40 arena) with 30 and 50 cells. Lookup: latency of ``gwr(x)`` for one
sample and for batches. Every figure is the median over ``--repeats`` runs. Prints a table and
writes JSON (atomically) to ``outputs/benchmarks/gwr.json``. Runs in well under a minute.

    python benchmarks/bench_gwr.py [--samples 5000] [--repeats 5] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch

from navhrl.modules.gwr import GWR

A_T = 0.42  # gives maps of roughly 25-35 nodes on these data (the paper's sizes: 6-30)


def place_cells(n: int, cells: int, seed: int = 0) -> torch.Tensor:
    """Gaussian place fields along a reflecting random walk (one unit per sample)."""
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([60.0, 40.0])
    heading = torch.cumsum(0.5 * torch.randn(n, generator=g), 0)
    free = size / 2 + torch.cumsum(torch.stack([heading.cos(), heading.sin()], 1), 0)
    pos = size - ((free % (2 * size)) - size).abs()
    centres = torch.rand(cells, 2, generator=g) * size
    widths = 8 + 7 * torch.rand(cells, generator=g)
    d2 = ((pos[:, None, :] - centres[None]) ** 2).sum(-1)
    return torch.exp(-d2 / (2 * widths**2)) + 0.01 * torch.randn(n, cells, generator=g)


def bench_fit(dim: int, samples: int, repeats: int) -> dict[str, float]:
    data = place_cells(samples, dim)
    rates, sizes = [], []
    for r in range(repeats):
        gwr = GWR(a_T=A_T, max_epochs=1, seed=r)
        start = time.perf_counter()
        gwr.fit(data)
        rates.append(samples / (time.perf_counter() - start))
        sizes.append(gwr.n_nodes)
    return {
        "dim": dim,
        "samples": samples,
        "samples_per_s": statistics.median(rates),
        "us_per_sample": 1e6 / statistics.median(rates),
        "n_nodes": statistics.median(sizes),
    }


def bench_lookup(gwr: GWR, batch: int, repeats: int) -> dict[str, float]:
    x = place_cells(max(batch, 64), gwr.dim, seed=1)[:batch]
    query = x[0] if batch == 1 else x
    calls = max(1, 20_000 // batch)  # enough calls per repeat to time tiny batches
    gwr(query)  # warm-up
    times = []
    with torch.inference_mode():
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(calls):
                gwr(query)
            times.append((time.perf_counter() - start) / calls)
    t = statistics.median(times)
    return {
        "dim": gwr.dim,
        "n_nodes": gwr.n_nodes,
        "batch": batch,
        "us_per_call": 1e6 * t,
        "us_per_sample": 1e6 * t / batch,
    }


def write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000, help="samples per fitting epoch")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (median)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmarks/gwr.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    t0 = time.perf_counter()
    fit = [bench_fit(dim, args.samples, args.repeats) for dim in (30, 50)]
    lookup = []
    for dim in (30, 50):
        gwr = GWR(a_T=A_T, max_epochs=3).fit(place_cells(args.samples, dim))
        lookup += [bench_lookup(gwr, batch, args.repeats) for batch in (1, 64, 1024, 16384)]

    print(f"GWR fitting (one epoch, median of {args.repeats}, {args.threads} thread(s))")
    print(f"{'dim':>5} {'samples':>8} {'nodes':>6} {'samples/s':>11} {'us/sample':>10}")
    for r in fit:
        print(
            f"{r['dim']:>5} {r['samples']:>8} {r['n_nodes']:>6.0f} "
            f"{r['samples_per_s']:>11.0f} {r['us_per_sample']:>10.1f}"
        )
    print(f"\nGWR lookup gwr(x) (median of {args.repeats})")
    print(f"{'dim':>5} {'nodes':>6} {'batch':>7} {'us/call':>10} {'us/sample':>10}")
    for r in lookup:
        print(
            f"{r['dim']:>5} {r['n_nodes']:>6} {r['batch']:>7} "
            f"{r['us_per_call']:>10.1f} {r['us_per_sample']:>10.3f}"
        )
    payload = {
        "benchmark": "gwr",
        "torch": torch.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "threads": args.threads,
        "repeats": args.repeats,
        "a_T": A_T,
        "fit": fit,
        "lookup": lookup,
        "wall_s": time.perf_counter() - t0,
    }
    assert all(math.isfinite(r["samples_per_s"]) for r in fit)
    write_json(args.out, payload)
    print(f"\nwrote {args.out} ({payload['wall_s']:.1f} s)")


if __name__ == "__main__":
    main()
