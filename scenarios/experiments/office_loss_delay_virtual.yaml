name: office_loss_delay_virtual
description: >
  The virtual-clock twin of office_loss_delay: the same office, loss and delay grid and
  seeds, with the realtime clock's model (asynchronous robots at 10 Hz, disc motion at 20
  Hz, delays in seconds) on the world's own clock, so every run replays bit for bit from its
  seed and takes seconds instead of two minutes.
base: ../paper_office.yaml
clock: virtual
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
