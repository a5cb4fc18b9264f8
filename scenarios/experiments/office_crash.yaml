name: office_crash
description: >
  One, then two, of the office's six robots crash mid-run (for agents as processes, a real
  SIGKILL). The survivors must re-cover the area: their H_final is compared with a reference
  run of the survivors started where they stood at the (last) crash.
base: ../paper_office.yaml
clock: lockstep
agents: processes
repetitions: 3
seed: 0
baseline: true
survivor_reference: true
axes:
  faults.robots:
    - [{robot: 4, at: 40, do: crash}]
    - [{robot: 4, at: 40, do: crash}, {robot: 1, at: 40, do: crash}]
  faults.delay:
    - {fixed: 0}
    - {fixed: 0, jitter: uniform, low: 0, high: 2}
