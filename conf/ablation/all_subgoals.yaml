# @package agent
# The default recipe with any node but the current one as a subgoal, not only neighbours.
neighbour_subgoals: false
