# Two rooms joined by a 0.75 m corridor: narrower than two robots of radius 0.2 m side by
# side, so they pass it in single file; the density pulls them into the right-hand room.
name: narrow_corridor
description: Single-file corridor between two rooms, 3 robots
seed: 0
units: m
map:
  image: maps/narrow_corridor.png
  resolution: 0.05
grid:
  cell_px: 5
gvd:
  prune_length: 1.0
density:
  kind: gaussian
  amplitude: 5
  center: [25.0, 7.5]
  sigma: 2.5
robots:
  radius: 0.2
  positions: [[3.0, 7.5], [5.0, 10.0], [5.0, 5.0]]
