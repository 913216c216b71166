# An L-shaped room: the 60 x 40 box without its upper-left 25 x 18 quadrant.
layout: l_room
