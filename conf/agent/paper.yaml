# The hierarchical agent as the paper describes it (Section 5.4.1, Algorithm 1): one robot, one
# update of 32 per step, a decision every step, any node as a subgoal, the squared TD loss. It
# keeps three rules the text leaves open (docs/method.md): the semi-MDP discount gamma^M, no
# subgoal in the current node, standardised inputs. A comparison row (docs/findings.md).
# Everything not set here is `agent=hrl`'s.
defaults:
  - hrl
  - _self_
envs: 1                      # Algorithm 1: one robot
loss_function: l2            # squared TD error, the gradient of Eq. 6-7
max_grad_norm: null          # no gradient clipping
hindsight: 0                 # no relabelling
input_noise: 0.0             # no noise on replayed inputs
action_repeat: 1             # a decision every env step
discount_unit: step
option_unit: step
node_change_per: step        # -0.05 on every step whose PC-GWR node changes
target_subgoal: false        # every subgoal is reached by entering its node
target_entry: false
neighbour_subgoals: false    # any node but the current one
no_return: false
no_reverse: false            # any of the 8 moves at every decision
high:
  batch_size: 32             # mini-batch (paper)
  updates_per_transition: 1.0  # one update per stored option transition
  target_update: 100
low:
  batch_size: 32             # mini-batch (paper)
  updates_per_transition: 1.0  # one update per low-level step
