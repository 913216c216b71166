# @package _global_
# Figure 9 / Table 2's comparison at laptop scale: 6, 14, 30 subgoals and the flat D-DQN,
# 3 seeds each (encoders and maps are trained once and shared by all 12 jobs).
# Run with `navhrl -m experiment=laptop_comparison hydra/launcher=joblib`.
defaults:
  - laptop
hydra:
  sweeper:
    params:
      paradigm: hrl6,hrl14,hrl30,ddqn
      seed: range(3)
