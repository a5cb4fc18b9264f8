name: office_noise
description: >
  Localisation noise on the pose the world gives each robot, with bursty (Gilbert-Elliott)
  loss and duplicated messages: the robots' own rule must still keep them apart.
base: ../paper_office.yaml
clock: lockstep
repetitions: 2
seed: 0
axes:
  faults.localization: [{sigma: 0.0}, {sigma: 0.1}, {sigma: 0.25}]
  faults.loss:
    - {model: gilbert_elliott, p_good_bad: 0.05, p_bad_good: 0.25, loss_bad: 1.0}
    - 0.0
  faults.duplicate: [0.0, 0.2]
