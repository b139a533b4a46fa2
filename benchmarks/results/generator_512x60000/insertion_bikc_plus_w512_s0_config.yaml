method: bikc_plus
seed: 0
plugins: []
plugin_dirs:
- plugins
stages:
- record
- label
- fit_keypose
- fit_trajectory
- evaluate
- report
run:
  root: runs
  name: w512_s0
task:
  name: insertion
  cameras: []
  resolution:
  - 240
  - 320
  render_quality: fast
  episode_len: 400
  stage_min_steps: 3
  variant: []
  object_scale: 0.8
  distractors: 3
  mode_ratio: 0.5
  expert_revision: 2
data:
  path: null
  root: data
  episodes: 50
  episodes_per_shard: 10
  noise: 0.0
  dart: 0.01
  dart_steps: 10
  jpeg_quality: 90
  workers: 2
keyposes:
  rules:
  - name: gripper_event
    source: action
    smooth_window: 5
    rate_threshold: 0.01
    closing: start
  - name: ee_stall
    source: action
    smooth_window: 5
    speed_threshold: 0.02
    min_moving_steps: 20
  min_gap: 40
  bimanual_min_gap: 70
  bimanual_merge: share
  identifier:
    name: sim_contact
  merge:
    name: coordination
  principles:
  - 1
  - 2
  - 3
  handover_max_gap: 25
  fill_gap: 5
  objects: []
  surfaces:
  - table
  values: qpos
  name: null
keypose_predictor:
  encoder:
    name: state
    hidden_dims:
    - 256
    out_dim: 64
  network:
    name: mlp
    hidden_dims:
    - 256
    - 256
    - 256
    step_embed_dim: 64
    activation: mish
    conditioning: concat
    input_gain: true
    input_gate: false
    keypose_skip: false
    smooth_basis: 0
  head:
    name: consistency
    sigma_min: 0.002
    sigma_max: 80.0
    sigma_data: 0.5
    rho: 7.0
    s0: 10
    s1: 10
    noise_sampling: uniform
    lognormal_mean: -1.1
    lognormal_std: 2.0
    huber: fixed
    huber_c: 0.0064
    sample_sigmas: []
    sample_temperature: 1.0
    sample_average: 1
    clip_sample: true
  mode_loss_weight: 1.0
  mode_hidden: 256
  obs_horizon: 2
  use_object_state: true
  max_steps: 20000
trajectory:
  keypose: next
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  use_object_state: true
  encoder:
    name: state
    hidden_dims:
    - 256
    out_dim: 64
  network:
    name: mlp
    hidden_dims:
    - 512
    - 512
    - 512
    step_embed_dim: 64
    activation: mish
    conditioning: concat
    input_gain: true
    input_gate: false
    keypose_skip: false
    smooth_basis: 0
  head:
    name: consistency
    sigma_min: 0.002
    sigma_max: 80.0
    sigma_data: 0.5
    rho: 7.0
    s0: 10
    s1: 10
    noise_sampling: uniform
    lognormal_mean: -1.1
    lognormal_std: 2.0
    huber: fixed
    huber_c: 0.0064
    sample_sigmas: []
    sample_temperature: 1.0
    sample_average: 1
    clip_sample: true
  max_steps: 60000
  switch_eps: 0.06
  switch_pad: reach
  switch_joints: all
  clock_steps: 200
  members: 1
train:
  batch_size: 64
  lr: 0.0001
  weight_decay: 1.0e-06
  warmup_steps: 200
  max_steps: 6000
  grad_clip: 1.0
  val_every_steps: 1000
  val_episodes: 5
  num_workers: 0
  shuffle_buffer: 2000
  ema: true
  devices: 1
  accelerator: auto
  threads: null
  state_noise: 0.0
  precision: '32'
  channels_last: false
  compile: false
  snapshot_every_steps: 0
evaluate:
  episodes: 300
  seeds: 1
  seed_offset: 0
  seed_set: tuning
  workers: 2
  batch_size: 1
  checkpoint: last
  ema: true
  device: auto
  eps: 0.06
  mode_threshold: 0.5
  reach_on: qpos
  coordination_norm: per_arm
  reach_joints: all
  repredict: never
  execution: chunk
  ensemble_m: 0.01
  chunk_smoothing: 1
  videos: 0
  video_resolution:
  - 240
  - 320
