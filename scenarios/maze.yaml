# A 9 x 9 perfect maze with 3 m corridors: the GVD is the maze's centre lines.
name: maze
description: Maze, 4 robots start at one corner, the density sits at the far corner
seed: 0
units: m
map:
  image: maps/maze.png
  resolution: 0.05
grid:
  cell_px: 10
gvd:
  prune_length: 1.0
density:
  kind: gaussian
  amplitude: 5
  center: [24.0, 3.0]
  sigma: 6.0
robots:
  radius: 0.25
  positions: [[1.7, 25.7], [4.7, 25.7], [1.7, 22.7], [4.7, 22.7]]   # corridor centres
