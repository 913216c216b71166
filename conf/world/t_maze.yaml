# A T-maze: a 16-wide stem (start at its foot) below a 60 x 14 cross bar (target at its right end).
layout: t_maze
