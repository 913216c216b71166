# The hierarchical agent (Section 4.3 / 5.4.1, Algorithm 1): H_DQN picks a PC-GWR node as the
# subgoal, L_DQN moves towards it with the 8 compass actions. The paper's networks, learning
# rates, buffers, discount and rewards (+2 at the target, -1 on collision, 1000 steps, step 0.2
# are in `env`), with the changes that make it reach the target; each is in docs/method.md with
# its reason. `agent=paper` is the paper's recipe as printed, `agent=ddqn` the flat baseline.
kind: hrl                    # hrl: H_DQN picks PC-GWR nodes as subgoals, L_DQN reaches them
episodes: 44000              # training episodes (the length of Figure 9's curves)
envs: 256                    # robots trained in parallel, one batched env step each: at the
                             # same updates per transition 1.6-2.1x the env steps/s of 64 with
                             # as good a policy (512: 55% live from random starts; findings.md)
gamma: 0.99                  # discount of both levels (paper)
option_steps: 100            # an option times out after 100 L_DQN decisions (paper: steps)
phase1_episodes: 2000        # two-phase training: phase 1 length (not given; ~5% of the run)
phase1_option_steps: 30      # phase 1 limits an option's steps (paper: "we limit", value not given)
loss_function: smooth_l1     # Huber TD loss (the squared loss diverged at this replay ratio)
max_grad_norm: 10.0          # gradient-norm clip (same reason)
normalize_inputs: true       # standardise place cells by their exploration mean/std (not in paper)
input_clip: 5.0              # ... and clip them to +-5 std (ICA tails; null: no clip)
input_noise: 0.2             # Gaussian noise on the place cells of replayed transitions, in
                             # exploration std: the cache's interpolation differs from the live
                             # network by 0.1-0.2 std on average (not in the paper; 0: none)
encoding: cache              # training observations: cache (the real place-cell network on a pose
                             # grid, interpolated) or live (render + encode every step); the final
                             # evaluation always runs live
cache_spacing: 0.25          # pose-grid step (x 8 compass headings); step size is 0.2
smdp: true                   # H_DQN bootstraps with gamma^M, M = the option's decisions (Eq. 4)
mask_current_node: true      # H_DQN never picks the node it is in (a one-step "stay" option)
timeout_ends_episode: true   # a timed-out option fails: terminal for H_DQN, ends the episode
                             # ("the episode terminates without a positive reward", Sec. 5.4.1)
hindsight: 1                 # the decision entering a node is stored again with that node as its
                             # subgoal (hindsight experience replay; not in the paper)
action_repeat: 8             # a compass move repeats up to 8 steps, stopping when the PC-GWR node
                             # changes (frame-skip, Mnih et al. 2015; not in the paper)
discount_unit: decision      # gamma per L_DQN decision; M in gamma^M counts decisions
option_unit: decision        # option_steps and phase1_option_steps count L_DQN decisions
node_change_per: option      # the -0.05 high-level state change: once per option that ends in
                             # another node than it started in (step: every node change)
target_subgoal: true         # the target's node, learned as the node the robot is in when it
                             # reaches the target: an option towards it ends at the target
target_entry: true           # ... but an option from another node ends on entering that node
neighbour_subgoals: true     # H_DQN picks only map neighbours of its node (PC-GWR edges; the
                             # paper's H_DQN learns reachability from failed options)
no_return: true              # ... and not the node the robot came from (no ping-pong)
no_reverse: true             # L_DQN never reverses its last move (no two-step loops at borders)
high:                        # H_DQN: 30 place cells -> one Q-value per subgoal (Eq. 6)
  hidden: [64, 64]           # Figure 8b's layer sizes are not in the text
  lr: 5.0e-4                 # Adam learning rate (paper)
  buffer_size: 3000          # replay memory D_H (paper)
  batch_size: 128            # 4 x the paper's 32 ...
  updates_per_transition: 0.25   # ... every 4th option transition: 32 samples per transition
  target_update: 25          # C: optimiser steps between target copies (not given)
  eps_init: 1.0              # epsilon-greedy from 1 ... (paper)
  eps_end: 0.1               # ... to 0.1 (paper)
  eps_anneal_episodes: 42000 # over the rest of training, counted from phase 2
  warmup: 32                 # transitions in D_H before the first update
low:                         # L_DQN: 30 place cells + one-hot subgoal -> 8 Q-values (Eq. 7)
  hidden: [128, 128]         # Figure 8b's layer sizes are not in the text
  lr: 1.0e-4                 # Adam learning rate (paper)
  buffer_size: 8000          # replay memory D_L (paper)
  batch_size: 256            # 8 x the paper's 32 ...
  updates_per_transition: 0.125  # ... every 8th decision: 32 samples per decision (paper)
  target_update: 1000        # C: optimiser steps between target copies (not given)
  eps_init: 1.0              # epsilon-greedy from 1 ... (paper)
  eps_end: 0.1               # ... to 0.1 (paper)
  eps_anneal_episodes: 44000 # over the duration of training (paper)
  warmup: 32                 # transitions in D_L before the first update
rewards:                     # the agent's rewards on top of the env's (Section 5.4.1)
  node_change: -0.05         # extrinsic, per high-level state change (PC-GWR node change)
  subgoal: 0.2               # intrinsic, the subgoal node is reached
  collision: -1.0            # intrinsic, collision
  step: -0.01                # intrinsic, every other step
eval_every: 500              # greedy evaluation every this many training episodes (and at 0)
eval_episodes: 64            # greedy episodes from the fixed start per evaluation (random
                             # compass headings; on the training env)
validation_episodes: 64      # ... and from fixed random starts (a seed of their own): the run keeps
                             # the policy best on these as its result (0: the last policy)
final_eval_episodes: 256     # greedy episodes per setting of the final evaluation (live chain and
                             # cache, fixed and random starts)
checkpoint_every: 500        # training episodes between checkpoints (and at the end)
resume: true                 # continue from the agent's checkpoints if there are any
convergence_tol: 0.1         # converged: reward stays within 10% of its final plateau ...
convergence_window: 5        # ... the mean of the last 5 evaluations ...
success_threshold: 0.9       # ... whose success rate is at least 90% (else: not converged)
table1_columns: 6            # training points shown in Table 1 (paper: 0.2K ... 40K)
seed: ${seed}                # the global seed: network init, replay, start poses
