# @package agent
# The default recipe with H_DQN free to pick the node the robot came from.
no_return: false
