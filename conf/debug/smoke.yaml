# @package _global_
# A tiny run of every stage: seconds, not minutes (CI runs the pipeline through this).
explore:
  turning_frames: 200
  forward_frames: 200
  random_walk_frames: 100
  robots: 8
progress: false
encoder:
  layers:   # RatLab's geometry with 8 channels per node instead of 32
    - {grid: [63, 9], field: [10, 8], stride: [5, 4], sfa_dim: 8, output_dim: 8}
    - {grid: [8, 2], field: [14, 6], stride: [7, 3], sfa_dim: 8, output_dim: 8}
    - {grid: [1, 1], field: [8, 2], sfa_dim: 8}
  place_cells: 6
  hd_cells: 6
  baseline_cells: 6
  analysis:
    spacing: 8.0
    headings: 8
    cells_shown: 4
map:
  nodes: 6
  hd_nodes: 8
  subsample: 1
