# `hrl_fast` with what the session-3 diagnosis (docs/navigation.md, "Session 3") found the low
# level needs to learn to reach adjacent nodes from an oracle pose code (48% -> 91% in 500k env
# steps): hindsight relabeling and the paper's replay ratio, plus the stabilisers a paper-cell run
# needed at that ratio (the squared loss diverged), and session 5's action repeat. Not yet shown
# to reach the target greedily with the place cells as the state (issue 5).
# Use with `experiment=paper` (experiment=laptop sets its own update schedule for agent.low).
defaults:
  - hrl_fast
  - _self_
hindsight: 1                 # relabel the step entering a node with that node as the subgoal
action_repeat: 8             # a compass move repeats up to 8 steps, stopping at a node change (the
                             # low-level lab: 46% -> 90% adjacent-node success; docs/navigation.md,
                             # "Session 5"; agent.action_repeat=1: the session-4 recipe)
loss_function: smooth_l1     # Huber TD loss (the squared loss diverged at this replay ratio)
max_grad_norm: 10.0          # gradient-norm clip (same reason)
low:
  updates_per_transition: 0.125  # one update of 256 every 8th step: 32 samples per step (paper)
  target_update: 1000        # optimiser steps between copies (8000 env steps, as hrl_fast's 250)
