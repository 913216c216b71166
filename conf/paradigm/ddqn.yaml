# @package _global_
# Table 2 / Figure 9 paradigm: the flat D-DQN baseline (Section 5.4.2), alone.
defaults:
  - override /agent: ddqn
pipeline:
  baseline_agent: null
