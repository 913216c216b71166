# @package agent
# The default recipe with the option's step limits counted in env steps, not decisions.
option_unit: step
