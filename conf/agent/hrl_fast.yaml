# The hierarchical agent with batched robots and fewer but larger updates, for throughput on a
# small CPU machine (see docs/navigation.md, "Throughput"). Everything else is `hrl`'s.
defaults:
  - hrl
  - _self_
envs: 64                     # robots stepped together (one loop iteration = 64 env steps)
high:
  batch_size: 128            # 4 x the paper's 32 ...
  updates_per_transition: 0.25   # ... every 4th option transition: 32 samples per transition
  target_update: 25          # C / 4: the same number of option transitions between copies
low:
  batch_size: 256            # 8 x the paper's 32 ...
  updates_per_transition: 0.03125  # ... every 32nd step: 8 samples per step (paper: 32)
  target_update: 250         # optimiser steps between copies (8000 env steps; 32 diverged)
