# A density that moves (issue 36): the paper's office (Fig. 4), its Gaussian starting where
# the paper puts it, in the top-left room, then walking down the corridor's length and into
# a room on the right, a quarter of a cell per iteration. The density in force changes every
# 4 iterations (the time its centre takes to cross one cell); the robots track it, and the
# run may come to rest only after the last change (dsd.timeline).
name: moving_density
description: Office floor, 6 robots following a Gaussian that walks down the corridor
seed: 0
units: cells
map:
  image: maps/office.png
  resolution: 0.05      # m/px: 800 x 1200 px = 40 x 60 m
grid:
  cell_px: 10
gvd:
  prune_length: 2.0
metric:
  w1: 10
  w2: 1
density:
  kind: gaussian
  amplitude: 7
  center: [10, 110]     # the paper's, in cells
  variance: 50
  moves:
    path: [[40, 110], [40, 20], [66, 20]]   # along the corridor, then into a right-hand room
    speed: 0.25                              # cells per iteration
robots:
  radius: 0.25
  positions:
    - [8, 8]            # the paper's three groups of two
    - [12, 10]
    - [66, 40]
    - [72, 44]
    - [40, 70]
    - [39, 76]
run:
  max_iterations: 1200
