# @package agent
# The default recipe without the learned target node: every option ends on entering its
# subgoal node, the target's too.
target_subgoal: false
target_entry: false
