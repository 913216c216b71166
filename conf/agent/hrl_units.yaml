# `hrl_her` on the map's edges, with the low level's own units (docs/navigation.md, "Session 8"):
# with the 8-step action repeat a decision lasts 1-8 env steps, and the paper (no repeat) says
# "step" for the discount, the option's gamma^M and its 100-step limit; the -0.05 "high-level
# state change" is counted where the high level sees its state, at its decisions. Reaches the
# target greedily from the fixed start in 256 of 256 episodes at 44,000 episodes with seeds 0 and
# 1 (seed 1 converged at 41,000: reward 1.63, length 424.5; docs/navigation.md, "Sessions 9-10").
defaults:
  - hrl_her
  - _self_
neighbour_subgoals: true     # subgoals: the PC-GWR neighbours of the robot's node
no_return: true              # ... but not the node it came from
discount_unit: decision      # gamma per L_DQN decision; M in gamma^M counts decisions
option_unit: decision        # an option times out after 100 decisions
node_change_per: option      # -0.05 once per option that ends in another node than it started
