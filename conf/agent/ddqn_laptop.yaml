# The flat D-DQN baseline on `hrl_laptop`'s budget: the same robots, episodes, epsilon schedule,
# update schedule and learning rate as the hierarchical agent's L_DQN there, extrinsic rewards
# only (`ddqn`).
defaults:
  - ddqn_fast
  - _self_
episodes: 6000               # as hrl_laptop (paper: 44,000)
eval_every: 250              # as hrl_laptop
checkpoint_every: 1000       # as hrl_laptop
low:
  lr: 1.0e-3                 # as hrl_laptop's L_DQN (paper: 1e-4)
  eps_anneal_episodes: 5000  # eps 1 -> 0.1 by episode 5000, as hrl_laptop's L_DQN
