# @package agent
# The default recipe with L_DQN free to reverse its last move.
no_reverse: false
