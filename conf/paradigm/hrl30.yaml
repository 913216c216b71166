# @package _global_
# Table 2 / Figure 9 paradigm: the hierarchical agent with 30 subgoals (PC-GWR nodes), alone.
defaults:
  - override /agent: hrl
map:
  nodes: 30
pipeline:
  baseline_agent: null      # a sweep trains D-DQN as its own paradigm (paradigm=ddqn)
