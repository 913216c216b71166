# The flat baseline of Section 5.4.2: Double DQN from the 30 place cells to the 8 compass actions,
# extrinsic rewards only, in the same units as `agent=hrl`'s low level (the 8-step action repeat,
# gamma per decision) and with its networks, buffers and update schedule.
defaults:
  - hrl                      # everything not set here is the hierarchical agent's value
  - _self_
kind: ddqn                   # one Q-network, no subgoals
phase1_episodes: 0           # no two-phase training (there is no high level)
hindsight: 0                 # no subgoals to relabel
rewards:
  node_change: 0.0           # extrinsic = the env's +2 / -1 only (Table 2: converged reward 2.0)
