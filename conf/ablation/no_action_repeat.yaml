# @package agent
# The default recipe without action repeat: a decision every env step (docs/method.md).
action_repeat: 1
