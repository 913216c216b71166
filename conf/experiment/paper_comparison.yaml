# @package _global_
# The paper's full comparison (Figure 9 / Table 2): 6, 14, 30 subgoals and the flat D-DQN,
# 10 seeds each, at the paper's sizes. Run with `navhrl -m experiment=paper_comparison`
# (add hydra/launcher=joblib or hydra/launcher=submitit_slurm to run jobs in parallel).
defaults:
  - paper
hydra:
  sweeper:
    params:
      paradigm: hrl6,hrl14,hrl30,ddqn
      seed: range(10)
