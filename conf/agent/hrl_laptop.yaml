# HRL on a laptop budget (~9 min, one CPU thread): `hrl_fast`'s batched robots and updates, with
# the exploration schedule compressed from 44,000 to a few thousand episodes. Rewards, buffer
# sizes, discount and network sizes stay the paper's (`hrl`). It does NOT reach the target in this
# budget (L_DQN reaches adjacent nodes in only ~25% of the tries): docs/navigation.md,
# "Laptop runs".
defaults:
  - hrl_fast
  - _self_
episodes: 6000               # phase 2 episodes end at an option's time-out, so they are short
phase1_episodes: 2000        # L_DQN pre-training, ~1.2M env steps (hrl: 2000 of 44,000)
eval_every: 250              # 24 evaluations over the run (for the curve and the convergence)
checkpoint_every: 1000       # fewer checkpoints in a short run
high:
  eps_anneal_episodes: 3000  # eps_H 1 -> 0.1 from episode 2000 to 5000 (paper: over the run)
low:
  lr: 1.0e-3                 # 10 x the paper's 1e-4 for ~25x fewer samples than the paper's run
                             # (no measurable gain over 1e-4 in these runs)
  eps_anneal_episodes: 5000  # eps_L 1 -> 0.1 by episode 5000: the last 1000 mostly exploit
