# Clearpath's Husky "playpen" (a real SLAM map, ROS map_server format; see maps/NOTICE.md):
# a 20 x 20 m arena with boxes, a long beam and a row of small posts, inside a large frame
# of unknown space. Eight robots start together near its south wall.
name: playpen
description: Husky playpen arena, 8 robots, hot spots by the posts and in the far corner
seed: 0
units: m
map:
  ros: maps/playpen.yaml
grid:
  cell_px: 5            # 0.25 m cells
gvd:
  prune_length: 2.0
density:
  kind: mixture
  components:
    - {kind: gaussian, amplitude: 5, center: [45.0, 56.0], sigma: 3.0}
    - {kind: gaussian, amplitude: 4, center: [56.0, 44.0], sigma: 3.0}
    - {kind: uniform, value: 0.05}
robots:
  radius: 0.2
  positions: [[47.0, 42.0], [48.0, 42.0], [49.0, 42.0], [50.0, 42.0],
              [47.0, 43.0], [48.0, 43.0], [49.0, 43.0], [50.0, 43.0]]
run:
  max_iterations: 600
