# @package agent
# The default recipe without hindsight relabelling of the decisions that enter a node.
hindsight: 0
