# @package agent
# The default recipe with the squared TD loss of Eq. 6-7 and no gradient clipping.
loss_function: l2
max_grad_norm: null
