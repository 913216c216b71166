# @package _global_
# The built-in default: the whole pipeline (explore -> cells -> maps -> HRL + D-DQN -> report)
# in <= 20 minutes on a 2-core laptop, same world, camera, network geometry and rewards as the
# paper, fewer frames and episodes. `experiment=paper` restores the paper's sizes.
explore:
  turning_frames: 2500        # paper: 8000
  forward_frames: 2500        # paper: 10000
  random_walk_frames: 1500    # paper-like baseline of Figure 6a (8000 at paper scale)
encoder:
  hd_pairs: consecutive       # all frame pairs of a run (paper scale) overfit 2500 forward frames
                              # (135 runs): HD-GWR 26.1 deg against 19.4 with consecutive frames
  analysis:
    spacing: 3.0              # firing-map grid step (paper scale: 2.0)
    headings: 18              # 20 deg steps (paper scale: 36)
map:
  max_fits: 120               # fewer samples make the size a noisier step function of a_T: the
                              # 36-node HD-GWR search needed 40-120 fits here (paper scale: < 40)
agent:                        # batched robots, fewer but larger updates (as agent=hrl_fast) ...
  episodes: 3000              # ... and a 3000-episode run (paper: 44,000)
  envs: 64
  cache_spacing: 0.5          # pose-grid cache step (paper scale: 0.25; the step size is 0.2)
  phase1_episodes: 300        # 10% of the run, as 2000 of ~20,000 would be
  eval_every: 150
  checkpoint_every: 150
  high:
    batch_size: 128
    updates_per_transition: 0.25
    target_update: 25
    eps_anneal_episodes: 2400 # epsilon 1 -> 0.1 over phase 2 up to 90% of the run
  low:
    batch_size: 256
    updates_per_transition: 0.03125
    target_update: 250
    eps_anneal_episodes: 2700 # epsilon 1 -> 0.1 over 90% of the run
