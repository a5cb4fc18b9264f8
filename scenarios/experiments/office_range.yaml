name: office_range
description: >
  A communication range (metres), with and without line of sight through the walls: robots
  that cannot hear a neighbour cannot give way to it or share cells with it.
base: ../paper_office.yaml
clock: lockstep
repetitions: 2
seed: 0
axes:
  faults.range: [5.0, 10.0, 20.0, 40.0]
  faults.line_of_sight: [false, true]
