# The paper's first experiment (Sect. 6, Fig. 3): a simple room with a few obstacles.
# 3.79 x 2.91 m drawn as 728 x 582 px. The paper's numbers disagree slightly (3.79/728 =
# 5.21 mm/px but 2.91/582 = 5.00 mm/px); we keep the 728 px width at 3.79 m, so the image is
# 3.79 x 3.03 m. With 10 px cells and partial cells padded (not cropped) the grid is 73 x 59
# cells; the paper's 72 x 58 cropped them. The padded column and row hold only the outer wall.
name: paper_simple_room
description: Simple room, 5 robots, Gaussian A=7 at (67, 54) cells, sigma = sqrt(30) cells
seed: 0
units: cells            # robots.positions and density are in cells, origin lower-left
map:
  image: maps/simple_room.png
  resolution: 0.005206  # m/px = 3.79 m / 728 px
grid:
  cell_px: 10
gvd:
  prune_length: 0.25    # m
metric:
  w1: 10
  w2: 1
density:
  kind: gaussian
  amplitude: 7
  center: [67, 54]
  variance: 30          # sigma = sqrt(30) cells
robots:
  radius: 0.04          # m
  positions: [[4, 4], [12, 4], [4, 12], [20, 6], [8, 22]]
run:
  max_iterations: 400
  convergence_window: 3
