# BiKC (the conference version, Yu et al. 2024): keyposes merged straightforwardly (the union of both
# arms' keypose steps; merging lands with issue 4) and a deterministic keypose predictor.
method: bikc
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, label, fit_keypose, fit_trajectory, evaluate, report]
run:
  root: runs           # run folders: runs/<task>/<method>/<time>
  name: null           # default: the start time
task:                  # swap tasks with task=@configs/task/insertion.yaml
  name: transfer_cube
  cameras: [top]
  resolution: [240, 320]   # the paper's DownRes of its 480x640 top camera
  render_quality: fast     # shadows and multisampling off (same setting for recording and evaluation)
data:
  path: null             # an existing dataset (e.g. from tools/import_aloha.py); null: record demos
  root: data
  episodes: 50           # the paper trains on 50 scripted demonstrations per task
  episodes_per_shard: 10
  noise: 0.0
  workers: 2

keyposes:              # paper Sec. IV-B; per-task presets: keyposes=@configs/keyposes/insertion.yaml
  rules:
    - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01}
    - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
  min_gap: 10
  identifier: {name: sim_contact}   # or vlm (a chat-completions endpoint), or gripper (proprioceptive)
  merge: {name: union}              # BiKC: the union of both arms' keypose steps
  principles: [1, 2, 3]
  handover_max_gap: 25
  fill_gap: 5
  objects: [cube]
  surfaces: [table]

keypose_predictor:
  network: {name: mlp, hidden_dims: [256, 256, 256]}  # paper: 1-D UNet (lands with issue 5)
  head: {name: regression}
  mode_loss_weight: 1.0

trajectory:
  keypose: next
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  network: {name: mlp, hidden_dims: [512, 512, 512]}
  head: {name: consistency}
