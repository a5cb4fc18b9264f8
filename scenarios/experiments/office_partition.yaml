name: office_partition
description: >
  The office's robots split into two groups that cannot hear each other from iteration 20
  to 120; the partition then heals. The network must re-converge after the heal.
base: ../paper_office.yaml
clock: lockstep
repetitions: 3
seed: 0
axes:
  faults.partitions:
    - [{groups: [[0, 1, 2], [3, 4, 5]], start: 20, end: 120}]
    - [{groups: [[0, 1], [2, 3], [4, 5]], start: 20, end: 120}]
  faults.loss: [0.0, 0.2]
