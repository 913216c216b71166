# RatLab's default 60 x 40 box, no obstacles.
layout: rectangle
