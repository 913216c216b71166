# The flat baseline of Section 5.4.2: Double DQN from the 30 place cells to the 8 compass actions,
# extrinsic rewards only, the same env, loop, evaluation and parameters as the low level of `hrl`.
defaults:
  - hrl                      # everything not set here is the hierarchical agent's value
  - _self_
kind: ddqn                   # one Q-network, no subgoals
phase1_episodes: 0           # no two-phase training (there is no high level)
rewards:
  node_change: 0.0           # extrinsic = the env's +2 / -1 only (Table 2: converged reward 2.0)
low:                         # the flat network (`high` is unused)
  hidden: [128, 128]         # as L_DQN
  lr: 1.0e-4                 # as L_DQN ("the same training procedures and parameters")
  buffer_size: 8000          # as D_L
