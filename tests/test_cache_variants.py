"""HD-only options (``navhrl.stages.common.HD_ONLY``) retrain the HD network and the HD-GWR
only: the place-cell network, the PC-GWR and their data stay in the shared cache folders; the
job's thread count changes none of them."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import load_file

import navhrl.stages.maps as maps_module
from navhrl.cli import compose_config
from navhrl.stages.cells import trained_encoders
from navhrl.stages.common import hd_variant
from navhrl.stages.maps import trained_maps


def _stamps(folder) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.suffix == ".safetensors"}


def _threads_seen(monkeypatch) -> list[int]:
    """The torch thread count at each call of the maps' computation (the real one runs)."""
    seen = []
    real = maps_module._trained_maps

    def spy(*args):
        seen.append(torch.get_num_threads())
        return real(*args)

    monkeypatch.setattr(maps_module, "_trained_maps", spy)
    return seen


def test_hd_pairs_variants_share_the_place_cell_artefacts(tmp_path, monkeypatch) -> None:
    base = ["debug=smoke", f"paths.cache_dir={tmp_path}", "encoder.baseline=false"]
    old = compose_config([*base, "encoder.hd_pairs=consecutive"])
    new = compose_config([*base, "encoder.hd_pairs=all"])
    assert hd_variant(old) == "" and hd_variant(new) == ".hd_pairs-all"

    # CPU matmuls round differently with other thread counts: the maps and their data are
    # made with one, whatever the job has, so `threads` and `pipeline.parallel` keep them
    seen = _threads_seen(monkeypatch)
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        old_maps, old_data, maps_dir = trained_maps(old)
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
    old_nets, _, enc_dir = trained_encoders(old)
    before = _stamps(enc_dir) | _stamps(maps_dir)
    new_maps, new_data, new_maps_dir = trained_maps(new)
    new_nets, _, new_enc_dir = trained_encoders(new)
    assert (new_enc_dir, new_maps_dir) == (enc_dir, maps_dir)
    after = _stamps(enc_dir) | _stamps(maps_dir)
    # the place-cell artefacts were loaded, not made again; the HD ones are new files
    for name in ("place_cells.safetensors", "pc_gwr.safetensors", "map_data.safetensors"):
        assert after[name] == before[name], name
    assert set(after) - set(before) == {
        "hd_cells.hd_pairs-all.safetensors",
        "hd_gwr.hd_pairs-all.safetensors",
        "map_data.hd_pairs-all.safetensors",
    }
    assert torch.equal(old_data["pc_cells"], new_data["pc_cells"])
    assert torch.equal(old_maps["pc_gwr"].gwr.weights, new_maps["pc_gwr"].gwr.weights)
    assert not torch.equal(old_data["hd_cells"], new_data["hd_cells"])
    assert [layer.sfa1.pairs for layer in new_nets["hd_cells"].layers] == ["all"] * 3
    assert all(layer.sfa1.pairs == "consecutive" for layer in old_nets["hd_cells"].layers)
    # each variant's files hold its own data, and a rerun finds them
    stored = load_file(str(maps_dir / "map_data.hd_pairs-all.safetensors"))
    assert torch.equal(stored["hd_cells"], new_data["hd_cells"])
    again_maps, again_data, _ = trained_maps(old)
    assert torch.equal(again_data["hd_cells"], old_data["hd_cells"])
    assert torch.equal(again_maps["hd_gwr"].gwr.weights, old_maps["hd_gwr"].gwr.weights)
    assert _stamps(enc_dir) | _stamps(maps_dir) == after


def test_hd_projection_refits_only_the_hd_gwr(tmp_path) -> None:
    base = ["debug=smoke", f"paths.cache_dir={tmp_path}", "encoder.baseline=false"]
    base.append("encoder.hd_pairs=all")  # the paper's default (laptop: consecutive)
    plain_maps, _, folder = trained_maps(compose_config(base))
    before = _stamps(folder)
    cfg = compose_config([*base, "map.hd_projection=2"])
    assert hd_variant(cfg) == ".hd_pairs-all.hd_projection-2"
    assert hd_variant(cfg, ("encoder",)) == ".hd_pairs-all"
    maps, data, same = trained_maps(cfg)
    assert same == folder
    after = _stamps(folder)
    assert set(after) - set(before) == {"hd_gwr.hd_pairs-all.hd_projection-2.safetensors"}
    assert all(after[k] == v for k, v in before.items())  # the HD cells' data is shared
    hd = maps["hd_gwr"]
    assert hd.projection.shape == (6, 2) and hd.weights.shape[-1] == 2
    assert torch.equal(maps["pc_gwr"].gwr.weights, plain_maps["pc_gwr"].gwr.weights)
    assert hd(data["hd_cells"]).shape == (len(data["hd_cells"]),)
    for bad, match in (
        (["map.hd_projection=2", "map.hd_frames=forward"], "turning frames.*got 'forward'"),
        (["map.hd_projection=-1"], "must be >= 0"),
        (["map.hd_projection=7"], "exceeds the 6 HD cells"),
    ):
        with pytest.raises(ValueError, match=match):
            trained_maps(compose_config([*base, *bad]))


def test_pca_place_cells_share_the_hd_network_and_feed_the_maps(tmp_path) -> None:
    from navhrl.modules import HierarchicalSFA, PixelPCA
    from navhrl.stages.common import exploration_dataset

    base = ["debug=smoke", f"paths.cache_dir={tmp_path}", "encoder.baseline=false"]
    sfa, pca = compose_config(base), compose_config([*base, "encoder.place_model=pca"])
    sfa_nets, _, enc_dir = trained_encoders(sfa)
    before = _stamps(enc_dir)
    pca_nets, _, pca_enc_dir = trained_encoders(pca)
    assert pca_enc_dir == enc_dir
    after = _stamps(enc_dir)
    assert set(after) - set(before) == {"place_cells.place_model-pca.safetensors"}
    assert all(after[name] == stamp for name, stamp in before.items())  # nothing retrained
    assert isinstance(sfa_nets["place_cells"], HierarchicalSFA)
    assert isinstance(pca_nets["place_cells"], PixelPCA)
    assert pca_nets["hd_cells"].state_dict().keys() == sfa_nets["hd_cells"].state_dict().keys()

    # the known answer: the whitened top principal components of the turning frames' pixels
    splits, _, _ = exploration_dataset(pca)
    pixels = splits["turning"]["pixels"]
    y = pca_nets["place_cells"](pixels).double()
    dim = int(pca.encoder.place_cells)
    cov = torch.cov(y.T)
    torch.testing.assert_close(cov, torch.eye(dim, dtype=torch.float64), atol=1e-3, rtol=0)

    # the maps (keyed by the encoder group) are built on the PCA place cells, in their own folder
    _, sfa_data, sfa_maps = trained_maps(sfa)
    _, pca_data, pca_maps = trained_maps(pca)
    assert pca_maps != sfa_maps
    assert pca_data["pc_cells"].shape == sfa_data["pc_cells"].shape
    assert not torch.allclose(pca_data["pc_cells"], sfa_data["pc_cells"])


def test_pc_diffusion_refits_only_the_pc_gwr_on_the_exploration_sequences(tmp_path) -> None:
    from navhrl.modules import CodedMap, DiffusedCode
    from navhrl.stages.common import pc_variant
    from navhrl.stages.maps import map_data_segments
    from navhrl.stages.navigate import agent_folder

    base = ["debug=smoke", f"paths.cache_dir={tmp_path}", "encoder.baseline=false"]
    plain = compose_config(base)
    plain_maps, _, folder = trained_maps(plain)
    before = _stamps(folder)
    diffused = ["map.pc_diffusion=3", "map.pc_prototypes=16", "map.pc_width=1.5"]
    cfg = compose_config([*base, *diffused])
    assert pc_variant(plain) == "" and pc_variant(cfg) == ".diffused-3-16-1.5"
    maps, data, same = trained_maps(cfg)
    assert same == folder
    after = _stamps(folder)
    assert set(after) - set(before) == {"pc_gwr.diffused-3-16-1.5.safetensors"}
    assert all(after[k] == v for k, v in before.items())  # the cells' data and HD-GWR shared
    pc = maps["pc_gwr"]
    assert isinstance(pc, CodedMap) and pc.n_nodes == int(cfg.map.nodes)
    assert torch.equal(maps["hd_gwr"].gwr.weights, plain_maps["hd_gwr"].gwr.weights)
    # the code is the one fitted on the maps' frames and their (robot, segment, phase) ids
    cells = data["pc_cells"].float()
    segments = map_data_segments(cfg, len(cells))
    assert segments.shape == (len(cells), 3)
    code = DiffusedCode.fit(cells, segments, 16, 3, 1.5, int(cfg.map.seed))
    assert torch.equal(pc.code(cells), code(cells))
    again, _, _ = trained_maps(cfg)  # loaded from its file
    assert torch.equal(again["pc_gwr"](cells), pc(cells))
    # the agents follow the PC-GWR; the code's settings shape nothing while it is off
    idle = compose_config([*base, "map.pc_prototypes=16"])
    assert agent_folder(idle) == agent_folder(plain) != agent_folder(cfg)
    wider = compose_config([*base, *diffused[:2], "map.pc_width=1.0000001"])
    assert pc_variant(wider) == ".diffused-3-16-1.0000001"
    assert agent_folder(wider) != agent_folder(cfg)
    with pytest.raises(ValueError, match=r"map.pc_prototypes must be in \[2, \d+\]"):
        trained_maps(compose_config([*base, "map.pc_diffusion=3", "map.pc_prototypes=100000"]))


def test_place_filter_keys_the_agent_and_fits_on_the_maps_frames(tmp_path) -> None:
    from navhrl.modules import PlaceFilter
    from navhrl.stages.maps import map_data_segments
    from navhrl.stages.navigate import agent_folder, place_filter

    base = ["debug=smoke", f"paths.cache_dir={tmp_path}", "encoder.baseline=false"]
    plain = compose_config(base)
    assert place_filter(plain, torch.zeros(3, 2)) is None
    # at their neutral values the filter's settings leave the agents' keys as they were
    neutral = compose_config([*base, "agent.place_filter=0", "agent.place_filter_floor=0.001"])
    assert agent_folder(neutral) == agent_folder(plain)
    cfg = compose_config([*base, "agent.place_filter=16"])
    floor = compose_config([*base, "agent.place_filter=16", "agent.place_filter_floor=0.01"])
    assert len({agent_folder(plain), agent_folder(cfg), agent_folder(floor)}) == 3
    _, data, _ = trained_maps(cfg)
    cells = data["pc_cells"].float()
    filt = place_filter(cfg, cells)
    segments = map_data_segments(cfg, len(cells))
    same = PlaceFilter.fit(cells, segments, 16, 0.001, int(cfg.map.seed))
    assert filt.n_prototypes == 16 and filt.floor == 0.001
    assert torch.equal(filt.walk, same.walk) and torch.equal(filt.means, same.means)
