# A door that closes and opens again (issue 36): the paper's office (Fig. 4), its Gaussian in
# the top-left room. At iteration 30, while the robots head for it, the room's only door
# (in the corridor's left wall) closes: the world recomputes the GVD and the grid of the new
# map, tells the robots, and they deploy on the rest of the floor. At iteration 160 the door
# opens again (restore: the map as loaded there), and they go in. A change waits while a
# robot stands where the new walls would be (dsd.timeline).
name: door_closes
description: Office floor, 6 robots; the top-left room's door closes at 30 and opens at 160
seed: 0
units: m
map:
  image: maps/office.png
  resolution: 0.05      # m/px: 800 x 1200 px = 40 x 60 m
  changes:
    - {at: 30, occupy: [16.8, 52.2, 17.25, 54.45]}    # the doorway, wall thick
    - {at: 160, restore: [16.8, 52.2, 17.25, 54.45]}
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
  center: [5, 55]       # the paper's (10, 110) cells
  variance: 12.5        # 50 cells^2
robots:
  radius: 0.25
  positions:            # the paper's three groups of two (moving_density.yaml's, in metres)
    - [4, 4]
    - [6, 5]
    - [33, 20]
    - [36, 22]
    - [20, 35]
    - [19.5, 38]
run:
  max_iterations: 1000
