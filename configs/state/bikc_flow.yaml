# BiKC+ with a flow-matching (rectified-flow) head at both levels instead of the consistency heads:
# the worked plugin example (plugins/flow_matching.py; the paper's Sec. VII-B names flow matching as
# future work). Sampling steps can be changed after training: tools/eval.py --sampling steps=1.
# Low-dim observations, sized for a 2-core CPU like configs/state/bikc_plus.yaml.
method: bikc_flow
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, label, fit_keypose, fit_trajectory, evaluate, report]
run:
  root: runs
  name: null
task:
  name: transfer_cube
  cameras: []            # state only: nothing is rendered while recording or evaluating
  render_quality: fast
data:
  path: null
  root: data
  episodes: 50           # as in the paper
  episodes_per_shard: 10
  noise: 0.0
  workers: 2

keyposes:                # paper Sec. IV-B
  rules:
    - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01}
    - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
  min_gap: 10
  bimanual_min_gap: 70   # merged keyposes closer than this merge into the later one (1 = none)
  identifier: {name: sim_contact}
  merge: {name: coordination}
  principles: [1, 2, 3]
  handover_max_gap: 25
  fill_gap: 5
  objects: []          # [] = the task's objects (so task=insertion needs no other change)
  surfaces: [table]

keypose_predictor:
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  network: {name: mlp, hidden_dims: [256, 256, 256], step_embed_dim: 64}
  head: {name: flow_matching, steps: 4, time_sampling: uniform}   # plugins/flow_matching.py
  mode_loss_weight: 1.0
  mode_hidden: 256
  obs_horizon: 2
  use_object_state: true

trajectory:
  keypose: next
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  use_object_state: true
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64}   # 16x faster than a small UNet on CPU
  head: {name: flow_matching, steps: 4, time_sampling: uniform}   # plugins/flow_matching.py

train:
  batch_size: 64
  lr: 1.0e-4
  weight_decay: 1.0e-6
  warmup_steps: 200
  max_steps: 6000
  grad_clip: 1.0
  val_every_steps: 1000
  val_episodes: 5
  num_workers: 0        # low-dim batches come from memory (no loader processes needed)
  ema: true

evaluate:
  episodes: 50
  seeds: 1             # one block of 50 on CPU (paper: 3 blocks); override evaluate.seeds=3
  workers: 2
  batch_size: 1
  checkpoint: last
  eps: 0.06            # paper: 0.06 in simulation
  mode_threshold: 0.5
  execution: chunk
  videos: 2            # rendered only for the videos (state policies never render)
  video_resolution: [240, 320]
