# Place- and head-direction-cell networks (Section 4.1, Figure 1; RatLab's hierarchical SFA).
# Layer geometry as (width, height) pairs over the 320 x 40 x 3 panorama.
layers:
  - {grid: [63, 9], field: [10, 8], stride: [5, 4], sfa_dim: 32, output_dim: 32}  # layer 1
  - {grid: [8, 2], field: [14, 6], stride: [7, 3], sfa_dim: 32, output_dim: 32}   # layer 2
  - {grid: [1, 1], field: [8, 2], sfa_dim: 32}        # layer 3: one node (outputs = cells)
noise_var: 0.05            # additive noise before each node's second SFA, training only
use_ica: true              # sparse-coding ICA layer on top (paper: MDP's CuBICA; here FastICA)
ica: {nonlinearity: logcosh, max_iter: 1000, tol: 1.0e-4}
rank_tol: 1.0e-8           # near-null directions dropped before whitening (relative eigenvalue)
chunk_size: 64             # frames per streamed training chunk (bounds memory)
place_cells: 30            # outputs of the place-cell network (paper: 30)
hd_cells: 50               # outputs of the head-direction network (paper: 50)
baseline: true             # also train the Figure 6a baseline on a plain RatLab walk
baseline_cells: 30         # its number of outputs
place_sequences: segment   # the place-cell network's SFA sequences: segment (each turn on the spot
                           # alone: every function of position is equally slow) or robot (each
                           # robot's turns in time order: the jumps between turns also count, so
                           # smooth functions of position are the slowest: localization 7.4 ->
                           # 6.3 units, but the cells depend more on the heading and the low
                           # level does worse; docs/findings.md)
place_model: sfa           # the place cells: sfa (this hierarchical SFA + ICA network), pca (the
                           # whitened top principal components of the same frames' pixels: the
                           # baseline without slowness, Lange et al. 2024) or ideal (Gaussian
                           # fields of the true position: an upper bound, not perception);
                           # pca and ideal are comparisons, never a default
hd_pairs: all              # frame pairs the HD network's slowness compares: consecutive (Eq. 1)
                           # or all pairs of one forward run (graph-based SFA's "clustered" graph,
                           # Escalante-B. & Wiskott 2013). Within a run the heading is constant
                           # (up to the drift) and the position is not, so "all" asks for
                           # invariance to the position along the whole run, not just from one
                           # frame to the next: HD-GWR median error 15.9 -> 9.3 deg (issue 4,
                           # docs/findings.md). Place cells: consecutive. Needs
                           # many runs: experiment=laptop (135 runs) sets consecutive.
seed: 0                    # training noise and ICA initialisation
# analysis grid for firing maps (Figure 5) and entropies (Eq. 8)
analysis:
  spacing: 2.0             # grid step between positions
  headings: 36             # directions per position (10 deg steps)
  clearance: ${explore.wall_offset}  # positions as far from walls as the explorer kept (5)
  cells_shown: 9           # cells per type in Figure 5
