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
env:
  max_steps: 60             # short episodes
agent:                      # a few episodes of navigation on the tiny maps
  episodes: 12
  envs: 4
  phase1_episodes: 4
  phase1_option_steps: 10
  option_steps: 30
  cache_spacing: 2.0
  eval_every: 6
  eval_episodes: 2
  validation_episodes: 2
  final_eval_episodes: 2
  checkpoint_every: 6
  high: {hidden: [16, 16], buffer_size: 256, warmup: 16, eps_anneal_episodes: 8}
  low: {hidden: [16, 16], buffer_size: 256, warmup: 16, eps_anneal_episodes: 12}
