# Hierarchical Double-DQN over the PC-GWR topological map (Section 4.3 / 5.4.1, Algorithm 1).
# The task's own numbers (+2 at the target, -1 on collision, 1000 steps, step 0.2) are in `env`.
# Where the paper gives no value, the comment says so and why this one.
kind: hrl                    # hrl: H_DQN picks PC-GWR nodes as subgoals, L_DQN reaches them
episodes: 44000              # training episodes (the length of Figure 9's curves)
envs: 1                      # robots trained in parallel (1: Algorithm 1; agent=hrl_fast: 64)
gamma: 0.99                  # discount of both levels (paper)
option_steps: 100            # an option ends after 100 steps without reaching its subgoal (paper)
phase1_episodes: 2000        # two-phase training: phase 1 length (not given; ~5% of the run)
phase1_option_steps: 30      # phase 1 limits an option's steps (paper: "we limit", value not given)
loss_function: l2            # squared TD error, the gradient of Eq. 6-7
max_grad_norm: null          # no gradient clipping (none in the paper)
normalize_inputs: true       # standardise place cells: mean/std over the states (not in paper)
input_clip: 5.0              # ... and clip them to +-5 std (ICA tails; null: no clip)
smdp: true                   # H_DQN bootstraps with gamma^M, M = the option's steps (issue 5, Eq. 4);
                             # false: one gamma per option (Eq. 6 as printed)
mask_current_node: true      # H_DQN never picks the node it is in (a one-step "stay" option)
timeout_ends_episode: true   # a timed-out option fails: terminal for H_DQN, ends the episode
                             # ("the episode terminates without a positive reward", Sec. 5.4.1)
hindsight: 0                 # relabel each robot's last K low-level steps with the node entered
                             # (not in the paper; 0: off)
target_subgoal: true         # the option towards the target's node ends at the target (the
                             # target is a point inside a node's region; not said in the paper)
target_entry: true           # ... but an option from another node ends on entering the target's node
                             # (false: at the target, however far; see NavigationTrainer)
neighbour_subgoals: false    # H_DQN picks only map neighbours of its node (PC-GWR edges; not in
                             # the paper, whose H_DQN learns reachability from failed options)
no_return: false             # H_DQN never picks the node the robot came from (no ping-pong across a
                             # region border, one step per option; not in the paper)
no_hub_subgoals: false       # with neighbour_subgoals: a node linked to more than half of the
                             # map (a hub, whose region has fragments along the walls) is never a
                             # subgoal (not in the paper; docs/navigation.md, "Session 7")
explore_repeat: 1            # L_DQN's random actions repeat n ~ zeta(2) <= this many steps
                             # (ez-greedy, Dabney et al. 2021; not in the paper; 1: off)
action_repeat: 1             # L_DQN's compass move repeats up to this many steps, stopping when the
                             # PC-GWR node changes (frame-skip, Mnih et al. 2015; not in the paper;
                             # 1: a decision every step; see docs/navigation.md, "Session 5")
discount_unit: step          # with action_repeat > 1: gamma per env step (step) or per L_DQN
                             # decision (decision: a repeated move's rewards summed, as in
                             # Mnih et al. 2015's frame-skip; M in gamma^M counts decisions;
                             # not in the paper; docs/navigation.md, "Session 8")
option_unit: step            # with action_repeat > 1: option_steps (and phase1_option_steps) count
                             # env steps (step) or L_DQN decisions (decision; not in the paper)
node_change_per: step        # the extrinsic -0.05 per high-level state change: on every step whose
                             # PC-GWR node changes (step), or once per option whose end node differs
                             # from its start node (option: the state the high level sees)
encoding: cache              # cache: real encoder precomputed on a pose grid; live: render+encode
cache_spacing: 0.25          # pose-grid step (x 8 compass headings); step size is 0.2
# H_DQN: 30 place cells -> one Q-value per subgoal (14 PC-GWR nodes); trained on options (Eq. 6)
high:
  hidden: [64, 64]           # Figure 8b's layer sizes are not in the text
  lr: 5.0e-4                 # Adam learning rate (paper)
  buffer_size: 3000          # replay memory D_H (paper)
  batch_size: 32             # mini-batch (paper)
  target_update: 100         # C: optimiser steps between target copies (not given)
  eps_init: 1.0              # epsilon-greedy from 1 ... (paper)
  eps_end: 0.1               # ... to 0.1 (paper)
  eps_anneal_episodes: 42000 # over the rest of training, counted from phase 2
  updates_per_transition: 1.0  # one update per stored option transition (Algorithm 1)
  warmup: 32                 # transitions in D_H before the first update
# L_DQN: 30 place cells + one-hot subgoal -> 8 compass-action Q-values (Eq. 7)
low:
  hidden: [128, 128]         # Figure 8b's layer sizes are not in the text
  lr: 1.0e-4                 # Adam learning rate (paper)
  buffer_size: 8000          # replay memory D_L (paper)
  batch_size: 32             # mini-batch (paper)
  target_update: 1000        # C: optimiser steps between target copies (not given)
  eps_init: 1.0              # epsilon-greedy from 1 ... (paper)
  eps_end: 0.1               # ... to 0.1 (paper)
  eps_anneal_episodes: 44000 # over the duration of training (paper)
  updates_per_transition: 1.0  # one update per low-level step (Algorithm 1)
  warmup: 32                 # transitions in D_L before the first update
# the agent's rewards on top of the env's (Section 5.4.1)
rewards:
  node_change: -0.05         # extrinsic, per high-level state change (PC-GWR node change)
  subgoal: 0.2               # intrinsic, the subgoal node is reached
  collision: -1.0            # intrinsic, collision
  step: -0.01                # intrinsic, every other step
# evaluation, results, checkpoints
eval_every: 500              # greedy evaluation every this many training episodes (and at 0)
eval_episodes: 8             # greedy episodes from the fixed start per evaluation (random headings)
checkpoint_every: 500        # training episodes between checkpoints (and at the end)
resume: true                 # continue from run_dir/checkpoints if there is one
convergence_tol: 0.1         # converged: reward stays within 10% of its final plateau ...
convergence_window: 5        # ... the mean of the last 5 evaluations ...
success_threshold: 0.9       # ... whose success rate is at least 90% (else: not converged)
table1_columns: 6            # training points shown in Table 1 (paper: 0.2K ... 40K)
seed: ${seed}                # the global seed: network init, exploration, replay, start poses
