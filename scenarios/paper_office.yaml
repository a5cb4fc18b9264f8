# The paper's second experiment (Sect. 6, Fig. 4): an office-like floor of 40 x 60 m,
# 80 x 120 cells of 0.5 m, Gaussian at (10, 110) cells with sigma = sqrt(50) cells.
# Six robots in three groups of two, starting in three different parts, some off the GVD.
name: paper_office
description: Office floor, 6 robots in three groups, Gaussian at (10, 110) cells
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
  center: [10, 110]
  variance: 50
robots:
  radius: 0.25
  positions:
    - [8, 8]            # group 1: bottom-left room
    - [12, 10]
    - [66, 40]          # group 2: a right-hand room
    - [72, 44]
    - [40, 70]          # group 3: the corridor
    - [39, 76]
run:
  max_iterations: 600
