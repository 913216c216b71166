# @package _global_
# The built-in default: the whole pipeline (explore -> cells -> maps -> HRL + D-DQN -> report)
# in 12-31 minutes on a 2-core laptop (docs/findings.md), same world, camera, network geometry
# and rewards as the paper, fewer frames and episodes. `experiment=paper` restores the paper's
# sizes.
explore:
  turning_frames: 8000        # the paper's: with 2500 (284 turns) the place cells' k-NN position
                              # error was 5.37 units against 0.60, and 6% of live episodes from
                              # random starts reached the target against 30% (docs/findings.md)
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
agent:                        # the same recipe, a shorter run with fewer updates:
  episodes: 9000              # a 9000-episode run (paper: 44,000); with 3000 neither agent reached
                              # the target live from the fixed start (docs/findings.md)
  cache_spacing: 0.5          # pose-grid cache step (interpolated; paper scale: 0.25)
  phase1_episodes: 900        # 10% of the run, as 2000 of ~20,000 would be
  eval_every: 900             # 11 greedy evaluations: 64 fixed-start episodes (at most 8
                              # distinct, one per compass heading) and 64 validation starts
  checkpoint_every: 900
  high:
    eps_anneal_episodes: 7800 # epsilon 1 -> 0.1 over phase 2 up to 90% of the run
  low:
    update_scale: 0.25        # a quarter of a preset's updates (agent=hrl: one of 256 every 32nd
                              # decision) and of its target-copy interval C (the same decisions
                              # per copy as at paper scale)
    eps_anneal_episodes: 8100 # epsilon 1 -> 0.1 over 90% of the run
