"""The networks' inputs and the PC-GWR swapped between the learned and the ideal place cells.

A diagnosis built outside the package, with an oracle: the ideal place cells read the true pose
(``navhrl.modules.ideal_place_cells``), so neither variant is perception or a recipe. It asks
which of the two parts of the learned cells' pipeline keeps the agent's greedy evaluations from
holding: the code the Q-networks read, or the map whose nodes end options, mask subgoals, drive
hindsight relabels and the learned target node.

    python docs/results/swings/map_swap.py ideal-map <navhrl overrides>
    python docs/results/swings/map_swap.py ideal-inputs <navhrl overrides>

``ideal-map``: the Q-networks read the learned cells (pose-grid cache in training, rendered and
encoded live in the final evaluation), standardised by the exploration frames' statistics as by
default; the node the robot is in is the ideal cells' PC-GWR applied to the ideal cells at the
pose, and the subgoal edges, the nodes' regions and Table 1's cells come from that map.
``ideal-inputs``: the Q-networks read the ideal cells at the pose (standardised by the ideal
cells of the exploration frames); the node is the learned cells' PC-GWR applied to the learned
cells (cache in training, rendered live at the end), with its edges.

Both maps must exist (``navhrl stage=maps`` with and without ``encoder.place_model=ideal``).
The agent folder gets a ``-swap-<variant>`` suffix, so neither run resumes the default's.
"""

from __future__ import annotations

import sys

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.data import Unbounded
from torchrl.envs import Compose, Transform, TransformedEnv

VARIANTS = ("ideal-map", "ideal-inputs")


def _ideal_cfg(cfg: DictConfig) -> DictConfig:
    icfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    icfg.encoder.place_model = "ideal"
    return icfg


def swapped_setup(cfg: DictConfig, variant: str, setup_of) -> dict:
    """The stage's setup (``navigation_setup``) with the map or the inputs taken from the ideal
    cells; everything else as the default's."""
    from navhrl.envs.navigation_env import NavigationEnv
    from navhrl.stages.cells import trained_encoders
    from navhrl.stages.common import make_renderer
    from navhrl.stages.maps import trained_maps
    from navhrl.stages.maps_analysis import node_regions
    from navhrl.stages.navigate import navigation_env_kwargs
    from navhrl.stages.navigate_analysis import node_mean_cells
    from navhrl.transforms import EncoderTransform, MapTransform, PoseCacheTransform

    base = setup_of(cfg)
    if base["cache"] is None:
        raise ValueError("map_swap.py needs agent.encoding=cache (the training chain's cache)")
    icfg = _ideal_cfg(cfg)
    nets, _, _ = trained_encoders(cfg)
    maps, data, _ = trained_maps(cfg)
    inets, _, _ = trained_encoders(icfg)
    imaps, idata, _ = trained_maps(icfg)
    pc_net, gwr = nets["place_cells"], maps["pc_gwr"]
    ideal_net, ideal_gwr = inets["place_cells"], imaps["pc_gwr"]
    if not torch.equal(data["pc_pose"], idata["pc_pose"]):
        raise ValueError("the two maps' exploration frames differ: rebuild both maps stages")
    learned_cells, ideal_cells = data["pc_cells"].float(), idata["pc_cells"].float()
    pose = data["pc_pose"][:, :2].float()
    renderer = make_renderer(cfg)
    env_kw = navigation_env_kwargs(cfg)
    cache = base["cache"]

    if variant == "ideal-map":  # the networks read the learned cells, the ideal map's nodes
        node_map, frame_nodes, net_cells = ideal_gwr, ideal_gwr(ideal_cells), learned_cells
    else:  # the networks read the ideal cells, the learned map's nodes
        node_map, frame_nodes, net_cells = gwr, gwr(learned_cells), ideal_cells

    def factory(live: bool):
        def make_env(batch: int, start_mode: str, seed: int):
            env = NavigationEnv(
                renderer.world,
                pixels=live,
                batch_size=batch,
                device=cfg.device,
                seed=seed,
                start_mode=start_mode,
                renderer=renderer,
                **env_kw,
            )
            learned = (
                EncoderTransform(pc_net, "pixels", "learned_cells")
                if live
                else PoseCacheTransform(cache, "pose", "learned_cells")
            )
            ideal = EncoderTransform(ideal_net, "pose", "ideal_cells", input_dims=1)
            if variant == "ideal-map":
                parts = [learned, ideal, MapTransform(ideal_gwr, "ideal_cells", "pc_node")]
                source = "learned_cells"
            else:
                parts = [learned, ideal, MapTransform(gwr, "learned_cells", "pc_node")]
                source = "ideal_cells"
            parts.append(CopyKey(source, "place_cells"))
            return TransformedEnv(env, Compose(*parts))

        return make_env

    regions = node_regions(frame_nodes, pose, node_map.n_nodes)
    return {
        **base,
        "make_env": factory(live=False),
        "make_live_env": factory(live=True),
        "n_cells": int(net_cells.shape[-1]),
        "n_nodes": int(node_map.n_nodes),
        "node_cells": node_mean_cells(net_cells, frame_nodes, node_map.n_nodes),
        "cell_stats": (net_cells.mean(0), net_cells.std(0)),
        "local_code": None,
        "centroid": regions["centroid"],
        "edges": node_map.edges,
    }


class CopyKey(Transform):
    """Copy one observation under another key (``place_cells``: the networks' input)."""

    def __init__(self, in_key: str, out_key: str) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])

    def _apply_transform(self, x: torch.Tensor) -> torch.Tensor:
        return x.clone()

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        src = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=src.shape, dtype=src.dtype, device=src.device
        )
        return observation_spec


def main(variant: str) -> None:
    if variant not in VARIANTS:
        raise SystemExit(f"variant must be one of {VARIANTS}, got {variant!r}\n\n{__doc__}")
    import navhrl.stages.navigate as nav
    from navhrl.cli import entry

    folder_of, setup_of = nav.agent_folder, nav.navigation_setup

    def agent_folder(cfg):
        f = folder_of(cfg)
        return f.with_name(f"{f.name}-swap-{variant}")

    nav.agent_folder = agent_folder
    nav.navigation_setup = lambda cfg: swapped_setup(cfg, variant, setup_of)
    sys.argv = [sys.argv[0], *sys.argv[2:]]
    entry()


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    main(sys.argv[1])
