# @package agent
# The default recipe with gamma per env step (and M in gamma^M counting env steps).
discount_unit: step
