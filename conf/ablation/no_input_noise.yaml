# @package agent
# The default recipe without noise on the replayed place cells.
input_noise: 0.0
