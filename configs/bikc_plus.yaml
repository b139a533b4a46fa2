# BiKC+ (paper: Sec. IV): a keypose predictor (consistency keypose head + MLP mode head) and a
# keypose-conditioned consistency trajectory generator. Reads top to bottom; override any key with
# `key=value`, or swap a whole component with `trajectory.head=@configs/head/ddpm.yaml`.
method: bikc_plus
seed: 0
plugins: []            # extra plugin modules to import (files in plugin_dirs are loaded by themselves)
plugin_dirs: [plugins]
# The pipeline, in order; in a reopened run folder (run.name=<existing>) finished stages are skipped.
stages: [record, label, fit_keypose, fit_trajectory, evaluate, report]
run:
  root: runs           # run folders: runs/<task>/<method>/<time>
  name: null           # default: the start time
task:                  # switch tasks with task=insertion (keeps these settings)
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
  dart: 0.0              # DART-style demonstrations (the state configs: task, 0.01 on Insertion); not measured with images
  workers: 2

keyposes:              # paper Sec. IV-B; per-task presets: keyposes=@configs/keyposes/insertion.yaml
  rules:
    - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01}
    - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
  min_gap: 10
  bimanual_min_gap: 70   # merged keyposes closer than this merge into the later one (1 = none)
  bimanual_merge: task   # what the merged arm's part becomes: the task's choice (share on Insertion, next elsewhere)
  identifier: {name: sim_contact}   # or vlm (a chat-completions endpoint), or gripper (proprioceptive)
  merge: {name: coordination}       # BiKC+'s coordination-driven merging
  principles: [1, 2, 3]
  handover_max_gap: 25
  fill_gap: 5
  objects: []          # [] = the task's objects (so task=insertion needs no other change)
  surfaces: [table]

keypose_predictor:     # paper Sec. IV-C: shared encoder, keypose head + MLP mode head
  encoder: {name: resnet18, width: 64, crop_ratio: 0.92, feature_dim: 256, use_state: true}  # from scratch, GroupNorm
  network: {name: unet1d, down_dims: [256, 512, 1024], kernel_size: 5, n_groups: 8, step_embed_dim: 128, keypose_embed_dim: 128}
  head:
    name: consistency  # paper appendix A: Karras discretization, s0=10 -> s1=160 curriculum, uniform i
    sigma_min: 0.002
    sigma_max: 80.0
    sigma_data: 0.5
    huber_c: 0.0064
    sample_sigmas: []  # one-step sampling
  mode_loss_weight: 1.0  # beta in L_k + beta * L_m
  mode_hidden: 256
  obs_horizon: 2

trajectory:            # paper Sec. IV-D
  keypose: next        # trained on k_{j+1}, the keypose it is given at deployment (docs/architecture.md)
  horizon: 16          # H_a
  n_action_steps: 8
  obs_horizon: 2       # H_o
  encoder: {name: resnet18, width: 64, crop_ratio: 0.92, feature_dim: 256, use_state: true}  # from scratch, GroupNorm
  network: {name: unet1d, down_dims: [256, 512, 1024], kernel_size: 5, n_groups: 8, step_embed_dim: 128, keypose_embed_dim: 128}
  head:
    name: consistency  # paper appendix A: Karras discretization, s0=10 -> s1=160 curriculum, uniform i
    sigma_min: 0.002
    sigma_max: 80.0
    sigma_data: 0.5
    huber_c: 0.0064
    sample_sigmas: []  # one-step sampling

train:                 # paper Sec. IV-E / appendix C
  batch_size: 64
  lr: 1.0e-4           # cosine to 0 after warm-up
  weight_decay: 1.0e-6
  warmup_steps: 500
  max_steps: 100000
  grad_clip: 1.0
  val_episodes: 5
  num_workers: 2
  ema: true            # EMA weights for evaluation (separate from the consistency teacher, mu = 0)

evaluate:              # closed loop on evaluation seeds (disjoint from the demos' seeds)
  episodes: 50         # rollouts per seed block
  seeds: 3             # seed blocks (paper: 3); results are mean +- std over blocks
  workers: 2
  batch_size: 1        # envs per worker stepped together (1: latency as one robot sees it)
  checkpoint: last
  eps: 0.06            # keypose reached: per-arm L2 over 7 joint values (paper: 0.06 in sim)
  mode_threshold: 0.5    # P(m = 1) above which a keypose is in coordination mode; 0: every one, 1: none
  execution: chunk        # execute n_action_steps of each generated chunk
  videos: 2
