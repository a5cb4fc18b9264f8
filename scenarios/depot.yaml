# The Nav2 "depot" map (real, ROS map_server format; see maps/NOTICE.md).
name: depot
description: Nav2 depot map, 6 robots, two hot spots
seed: 0
units: m
map:
  ros: maps/depot.yaml
grid:
  cell_px: 5            # 0.25 m cells
gvd:
  prune_length: 3.0
density:
  kind: mixture
  components:
    - {kind: gaussian, amplitude: 5, center: [25.0, 11.0], sigma: 3.0}
    - {kind: gaussian, amplitude: 3, center: [6.0, 4.0], sigma: 2.0}
    - {kind: uniform, value: 0.1}
robots:
  radius: 0.2
  positions: [[13.0, 7.0], [15.0, 7.0], [17.0, 7.0], [13.0, 9.0], [15.0, 9.0], [17.0, 9.0]]
