# The AWS RoboMaker small warehouse (a real SLAM map, ROS map_server format; see
# maps/NOTICE.md): shelves, pallets and a row of pillars. Ten robots start together in the
# loading area and cover two hot spots.
name: aws_small_warehouse
description: AWS small warehouse, 10 robots from the loading area, two hot spots
seed: 0
units: m
map:
  ros: maps/aws_small_warehouse.yaml
grid:
  cell_px: 5            # 0.25 m cells
gvd:
  prune_length: 2.0
density:
  kind: mixture
  components:
    - {kind: gaussian, amplitude: 5, center: [16.0, 11.0], sigma: 3.0}
    - {kind: gaussian, amplitude: 3, center: [5.0, 3.0], sigma: 2.0}
    - {kind: uniform, value: 0.1}
robots:
  radius: 0.2
  positions: [[18.0, 2.0], [19.0, 2.0], [20.0, 2.0], [21.0, 2.0], [18.0, 3.0],
              [19.0, 3.0], [20.0, 3.0], [21.0, 3.0], [18.0, 4.0], [19.0, 4.0]]
run:
  max_iterations: 600
