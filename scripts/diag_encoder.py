"""Shared set-up of the encoder diagnostics (``diag_place_invariance.py``,
``diag_hd_invariance.py``): the command line, the ``experiment=paper`` config with the given
overrides, and one network of the cells stage trained on its split (or loaded from
``<cache_dir>/diag_encoders/<name>-<hash>.safetensors``)."""

import argparse
import time
from pathlib import Path

import torch
from omegaconf import DictConfig

from navhrl.checkpoints import load_module, save_module
from navhrl.cli import compose_config
from navhrl.modules import HierarchicalSFA
from navhrl.stages.cells import NETWORKS, _sequences, make_encoder, sequence_key, slowness_pairs
from navhrl.stages.common import cache_key, exploration_dataset


def setup() -> tuple[argparse.Namespace, DictConfig, Path, dict]:
    """``--out DIR [--threads N] [overrides ...]`` -> args, config, output folder, splits."""
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("overrides", nargs="*")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = compose_config(["experiment=paper", "progress=false", *args.overrides])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    splits, _, _ = exploration_dataset(cfg)
    return args, cfg, out, splits


def trained_network(
    cfg: DictConfig, name: str, splits: dict
) -> tuple[HierarchicalSFA, float | None]:
    """Network ``name`` (``place_cells`` / ``hd_cells``) and its training seconds (None: loaded)."""
    split, dim_key = NETWORKS[name]
    dim, c = int(cfg.encoder[dim_key]), cfg.camera
    net = make_encoder(cfg.encoder, dim, (c.height, c.width, 3), slowness_pairs(cfg, name))
    key = cache_key(cfg, "world", "camera", "explore", "encoder")
    ckpt = Path(cfg.paths.cache_dir) / "diag_encoders" / f"{name}-{key}.safetensors"
    meta = {"kind": name, "output_dim": dim}
    if ckpt.is_file():
        return load_module(net, ckpt, expect=meta), None
    start = time.perf_counter()
    net.fit(_sequences(splits[split], sequence_key(cfg, name)))
    seconds = time.perf_counter() - start
    save_module(net, ckpt, meta)
    print(f"{name} network {ckpt.name}: trained in {seconds:.0f} s", flush=True)
    return net, seconds
