# `hrl_units` with a quarter of the low level's updates: one update of 256 every 32nd stored
# transition, 8 L_DQN samples per env step instead of the paper's 32 (as bench_navigate measures
# them), target copies every 250 updates (as many transitions between copies as `hrl_units`).
# For the 1-hour goal of issue 5: 44,000 episodes in
# 54 min on the 2-core machine (another training job on the other core) against 99 min for
# `hrl_units`; one seed (seed=1): 100% greedy success from the fixed start at 44,000 episodes
# (256 episodes), training success 24% / 73% at 20-24k / 40-44k (`hrl_units`: 23% / 76%), but
# its last evaluations are less stable (docs/navigation.md, "Sessions 9-10").
defaults:
  - hrl_units
  - _self_
low:
  updates_per_transition: 0.03125  # one update of 256 every 32nd stored transition
  target_update: 250         # optimiser steps between copies (8000 transitions, as hrl_units)
