# @package agent
# The default recipe with the -0.05 on every step whose PC-GWR node changes.
node_change_per: step
