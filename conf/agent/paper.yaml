# The hierarchical agent exactly as the paper prints it (Section 5.4.1, Algorithm 1): one robot,
# one update of 32 per step, a decision every step, any node as a subgoal, the squared TD loss.
# A comparison row: on the default world it does not reach the target within 44,000 episodes
# (docs/findings.md). Everything not set here is `agent=hrl`'s.
defaults:
  - hrl
  - _self_
envs: 1                      # Algorithm 1: one robot
loss_function: l2            # squared TD error, the gradient of Eq. 6-7
max_grad_norm: null          # no gradient clipping
hindsight: 0                 # no relabelling
action_repeat: 1             # a decision every env step
discount_unit: step
option_unit: step
node_change_per: step        # -0.05 on every step whose PC-GWR node changes
target_subgoal: false        # every subgoal is reached by entering its node
target_entry: false
neighbour_subgoals: false    # any node but the current one
no_return: false
high:
  batch_size: 32             # mini-batch (paper)
  updates_per_transition: 1.0  # one update per stored option transition
  target_update: 100
low:
  batch_size: 32             # mini-batch (paper)
  updates_per_transition: 1.0  # one update per low-level step
