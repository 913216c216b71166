# The flat D-DQN baseline with `hrl_fast`'s batched robots and update schedule.
defaults:
  - ddqn
  - _self_
envs: 64                     # robots stepped together
low:
  batch_size: 256            # 8 x 32 ...
  updates_per_transition: 0.03125  # ... every 32nd step: 8 samples per step (paper: 32)
  target_update: 250         # optimiser steps between copies (8000 env steps; 32 diverged)
