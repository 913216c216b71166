# The paper's world (Figure 4 / 8a): RatLab's 60 x 40 box with two obstacles that block the
# straight line from the lower-left start to the upper-right target (navhrl/envs/layouts.py).
layout: two_boxes
