# BiKC+ on the real ALOHA rig, with the paper's real-world settings: the four cameras cam_high, cam_low,
# cam_left_wrist and cam_right_wrist at 120x160 (the paper's DownRes of 4 x 480x640; crop 0.92 gives
# about its 110x150), eps = 0.2, two-step consistency sampling, 1000 epochs' worth of steps.
# Data: the rig's own episodes, imported and downscaled once:
#   python tools/import_aloha.py --src ~/aloha_data/<task> --out data/<task> --task aloha_real --resize 120x160
#   python tools/fit.py --config configs/real/bikc_plus.yaml data.path=data/<task>
# then deploy: python tools/serve.py --run runs/aloha_real/bikc_plus/<name> (README, "Deployment").
# There is no simulator behind the rig, so the pipeline stops after training (no record, no evaluate).
base: ../bikc_plus.yaml
stages: [record, label, fit_keypose, fit_trajectory]   # record: checks data.path
task:
  name: aloha_real
  cameras: [cam_high, cam_low, cam_left_wrist, cam_right_wrist]
  resolution: [120, 160]
data:
  path: null             # required: the imported episodes (tools/import_aloha.py --task aloha_real)
keyposes: {identifier: {name: gripper}}   # no contact sensing on the rig: contacts guessed from the grippers
keypose_predictor:
  # two-step sampling: one step from sigma_max, re-noised to 0.848188, one more. iCT re-noises to 0.821; we
  # take the nearest level the curriculum trains (its 161-level grid, index 62), because off the trained
  # levels the state configs' generators failed outright (docs/results.md, "Two-step sampling").
  head: {sample_sigmas: [0.848188]}
trajectory:
  head: {sample_sigmas: [0.848188]}
train:
  max_steps: 100000      # the paper: 1000 epochs on the rig; size it to your data (steps ~ epochs x frames / 64)
evaluate:
  eps: 0.2               # the paper's real-world threshold (0.06 in sim): the rig tracks its targets less tightly
