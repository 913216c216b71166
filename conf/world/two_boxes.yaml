# The paper's world (Figure 4 / 8a): RatLab's 60 x 40 box with two obstacles that block the
# straight line from the lower-left start to the upper-right target.
layout: two_boxes
boundary: [[0, 0], [60, 0], [60, 40], [0, 40]]   # arena polygon, counter-clockwise
walls: []                                        # extra wall segments [x0, y0, x1, y1]
boxes: [[18, 14, 26, 24], [36, 16, 44, 26]]      # obstacles [x_min, y_min, x_max, y_max]
start: [6, 6]                                    # navigation start (lower left)
target: [54, 34]                                 # navigation target (upper right)
