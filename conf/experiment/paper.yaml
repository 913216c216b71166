# @package _global_
# The paper's sizes (Sections 5.2-5.4): the schema's defaults, unchanged:
# 8000 turning + 10000 forward frames, RatLab's 32-channel network, 14 + 36 map nodes,
# 44,000 training episodes.
