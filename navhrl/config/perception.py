"""The cell networks and the topological maps (``encoder`` and ``map`` groups; Sections 4.1-4.2,
5.2-5.3)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from navhrl.choices import GWRActivity, HdFrames, HdPairs, MapNormalise, PlaceModel, PlaceSequences

__all__ = ["AnalysisConfig", "EncoderConfig", "GWRConfig", "MapConfig", "RATLAB_LAYERS"]


@dataclass
class AnalysisConfig:
    """The analysis grid of the firing maps (Figure 5) and the entropies (Eq. 8)."""

    #: grid step between positions
    spacing: float = 2.0
    #: directions per position (10 deg steps)
    headings: int = 36
    #: positions as far from the walls as the explorer kept
    clearance: float = "${explore.wall_offset}"
    #: cells per type in Figure 5
    cells_shown: int = 9


#: RatLab's three-layer network over the 320 x 40 panorama (Figure 1): each layer's grid of
#: nodes, receptive field and stride as (width, height); layer 3 is one node whose outputs are the
#: cells
RATLAB_LAYERS = (
    {"grid": [63, 9], "field": [10, 8], "stride": [5, 4], "sfa_dim": 32, "output_dim": 32},
    {"grid": [8, 2], "field": [14, 6], "stride": [7, 3], "sfa_dim": 32, "output_dim": 32},
    {"grid": [1, 1], "field": [8, 2], "sfa_dim": 32},
)


@dataclass
class EncoderConfig:
    """The place- and head-direction-cell networks (``encoder`` group; Section 4.1, Figure 1:
    RatLab's hierarchical SFA with an ICA layer on top)."""

    #: layer geometry over the 320 x 40 x 3 panorama (:data:`RATLAB_LAYERS`)
    layers: Any = field(default_factory=lambda: [dict(layer) for layer in RATLAB_LAYERS])
    #: additive noise before each node's second SFA, training only
    noise_var: float = 0.05
    #: sparse-coding ICA layer on top (paper: MDP's CuBICA; here FastICA)
    use_ica: bool = True
    #: FastICA's settings
    ica: Any = field(
        default_factory=lambda: {"nonlinearity": "logcosh", "max_iter": 1000, "tol": 1e-4}
    )
    #: near-null directions dropped before whitening (relative eigenvalue)
    rank_tol: float = 1e-8
    #: frames per streamed training chunk (bounds memory)
    chunk_size: int = 64
    #: outputs of the place-cell network (paper: 30)
    place_cells: int = 30
    #: outputs of the head-direction network (paper: 50)
    hd_cells: int = 50
    #: also train the Figure 6a baseline on a plain RatLab walk
    baseline: bool = True
    #: its number of outputs
    baseline_cells: int = 30
    #: the place-cell network's SFA sequences: segment (each turn on the spot alone: every function
    #: of position is equally slow) or robot (each robot's turns in time order: the jumps between
    #: turns also count, so smooth functions of position are the slowest: localization 7.4 -> 6.3
    #: units, but the cells depend more on the heading and the low level does worse;
    #: docs/findings.md)
    place_sequences: PlaceSequences = PlaceSequences.segment
    #: the place cells: sfa (this hierarchical SFA + ICA network), pca (the whitened top principal
    #: components of the same frames' pixels: the baseline without slowness, Lange et al. 2024) or
    #: ideal (Gaussian fields of the true position: an upper bound, not perception); pca and ideal
    #: are comparisons, never a default
    place_model: PlaceModel = PlaceModel.sfa
    #: frame pairs the HD network's slowness compares: consecutive (Eq. 1) or all pairs of one
    #: forward run (graph-based SFA's "clustered" graph, Escalante-B. & Wiskott 2013). Within a run
    #: the heading is constant (up to the drift) and the position is not, so "all" asks for
    #: invariance to the position along the whole run, not just from one frame to the next: HD-GWR
    #: median error 15.9 -> 9.3 deg (docs/findings.md). Place cells: consecutive. Needs
    #: many runs: experiment=laptop (135 runs) sets consecutive.
    hd_pairs: HdPairs = HdPairs.all
    #: training noise and ICA initialisation
    seed: int = 0
    #: the analysis grid of Figure 5 and Eq. 8
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)


@dataclass
class GWRConfig:
    """GWR constants (Marsland et al. 2002; Section 3.3). The paper gives none: these are the
    values of public GWR codes; ``a_T`` is chosen by the size search
    (:mod:`navhrl.modules.gwr_size`)."""

    #: firing threshold: insert only at well-trained (habituated) winners
    h_T: float = 0.1
    #: winner learning rate
    eps_b: float = 0.1
    #: neighbour learning rate
    eps_n: float = 0.01
    #: habituation rate of the winner
    tau_b: float = 0.3
    #: habituation rate of its neighbours
    tau_n: float = 0.1
    #: habituation constant
    alpha: float = 1.05
    #: initial firing counter
    h_0: float = 1.0
    #: stimulus strength
    S: float = 1.0
    #: edges older than this are removed
    a_max: int = 100
    #: passes over the data
    max_epochs: int = 5
    #: exp(-||x - w|| / (2 delta^2)); see navhrl/modules/gwr.py
    activity: GWRActivity = GWRActivity.paper


@dataclass
class MapConfig:
    """The topological maps (``map`` group; Section 4.2 / 5.3): GWR networks over the cell
    activities."""

    #: PC-GWR size: the number of subgoals (paper: 14; ablation: 6 / 30)
    nodes: int = 14
    #: HD-GWR size (paper: 36, i.e. 10 deg steps)
    hd_nodes: int = 36
    #: budget of the search over a_T that hits a map size exactly
    max_fits: int = 40
    #: feed every n-th exploration frame (consecutive frames are near copies)
    subsample: int = 2
    #: GWR initial nodes and sample order
    seed: int = 0
    #: cells -> GWR input: none | zscore | unit (z-score, then unit length; tames the heavy-tailed
    #: ICA outputs: HD error 37 -> 13 deg, docs/findings.md)
    normalise: MapNormalise = MapNormalise.unit
    #: PC-GWR input: 0 = the place cells; t > 0 = their code diffused t steps of a lazy random walk
    #: between k-means prototypes of the exploration frames, linked by consecutive frames of one
    #: turn or forward run (DiffusedCode in navhrl/modules/diffused_code.py; no pose). Paper scale,
    #: t = 20, five seeds: no hub node (degrees 2-6 against 4-13), HRL-14's late fall-backs a third
    #: as many, kept policies 97.7-99.2% live from random starts (94.1-95.7%); laptop scale (2500
    #: forward frames): HRL-14 0-25% live from the fixed start (100%), hence off (docs/findings.md)
    pc_diffusion: int = 0
    #: the diffused code's prototypes (k-means centres; at most the PC-GWR's training frames)
    pc_prototypes: int = 512
    #: the diffused code's kernel width, in median distances from a prototype to its nearest other
    pc_width: float = 1.0
    #: HD-GWR training frames: all (turning + forward, as the PC-GWR: each turn sweeps 360-720 deg
    #: on the spot, so every place is seen at all headings) or forward (the HD network's forward
    #: runs: headings uneven, 228-459 frames per 30 deg at paper scale). Median error on a
    #: validation split of the training frames (forward / turning val frames, 3 seeds): laptop 23.1
    #: / 18.0 -> 14.7 / 14.9 deg, paper 13.6 / 15.9 -> 13.4 / 15.7 deg; held-out grid (paper, seeds
    #: 0/1/2): 14.7 / 15.1 / no 36-node map in 40 fits -> 13.9 / 14.9 / 14.8 deg (more samples: the
    #: search is robust)
    hd_frames: HdFrames = HdFrames.all
    #: HD-GWR input: 0 = the normalised HD cells; k > 0 = their k directions that change most within
    #: a turn on the spot relative to within a straight run (unsupervised: the exploration's phases,
    #: no pose), standardised and scaled to unit length again. With 2: a ring of 36 nodes (as the
    #: paper's Figure 7b), median error 9.3 -> 6.5 deg (docs/findings.md); needs hd_frames=all
    hd_projection: int = 0
    #: the GWR constants of both maps
    gwr: GWRConfig = field(default_factory=GWRConfig)
    #: HD-GWR only: GWR constants that replace those of `gwr` (the PC-GWR keeps `gwr`), e.g.
    #: {max_epochs: 20}. Empty by default: training the HD-GWR to convergence (max_epochs 20; the
    #: tol rule stops it after 8-15 epochs) gave 13.3 / 15.8 -> 12.4 / 15.2 deg on the validation
    #: split (2 seeds, within their spread) but no gain on the held-out grid (paper, seeds 0/1/2:
    #: 13.9 / 14.9 / 14.8 -> 14.9 / 14.9 / 14.7 deg)
    hd_gwr: dict[str, Any] = field(default_factory=dict)
