name: office_loss_delay
description: >
  The paper's office floor under the realtime clock, with message loss and link delay:
  does the deployment stay safe and converge, and what does it cost in coverage? The bar:
  at 30 % loss and 0.5 +- 0.2 s delay, every seed converges with zero collisions and
  interferences, and the median H_final is within 5 % of the fault-free run.
base: ../paper_office.yaml
clock: realtime
agents: tasks
repetitions: 3
seed: 0
set:
  runtime: {max_time: 600, settle_time: 3.0}
axes:
  faults.loss: [0.0, 0.1, 0.3]
  faults.delay:
    - {fixed: 0.0}
    - {fixed: 0.3, jitter: uniform, low: 0.0, high: 0.4}   # 0.5 s +- 0.2 s
