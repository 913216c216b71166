# @package agent
# The default recipe without standardising (and clipping) the place cells.
normalize_inputs: false
