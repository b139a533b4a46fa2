# Keypose identification for Insertion (thresholds checked on the scripted demos).
rules:
  # closing: start puts the grasp keypose before the fingers close (they stop on peg and socket at an
  # opening that varies); the paper's rule is closing: stop (with min_gap: 10)
  - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01, closing: start}
  - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
min_gap: 40            # one keypose per arm at the grasp: its stall is detected while the fingers close
bimanual_min_gap: 70   # merges keyposes of the two arms closer than this (the later survives)
bimanual_merge: task   # the task's choice: share on Insertion, next on Transfer Cube (next | share | task)
identifier: {name: sim_contact}
merge: {name: coordination}
principles: [1, 2, 3]
handover_max_gap: 25
fill_gap: 5
objects: [peg, socket]
surfaces: [table]
