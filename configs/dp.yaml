# DP: Diffusion Policy baseline (Chi et al. 2023): DDPM with 100 training steps and a squared-cosine
# schedule, epsilon prediction, DDIM sampling with 10 steps in simulation (paper Table: Hyperparameters).
method: dp
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, fit_trajectory, evaluate, report]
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
  workers: 2

keyposes: null         # flat policy: no keyposes

keypose_predictor: null

trajectory:            # paper Sec. IV-D
  keypose: none
  horizon: 16          # H_a
  n_action_steps: 8
  obs_horizon: 2       # H_o
  encoder: {name: resnet18, width: 64, crop_ratio: 0.92, feature_dim: 256, use_state: true}  # from scratch, GroupNorm
  network: {name: unet1d, down_dims: [256, 512, 1024], kernel_size: 5, n_groups: 8, step_embed_dim: 128, keypose_embed_dim: 128}
  head:
    name: ddpm         # 100 training steps, squared cosine, epsilon prediction
    num_train_steps: 100
    sampler: ddim
    num_inference_steps: 10  # paper: 10 in simulation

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
  mode_threshold: 0.5
  execution: chunk        # execute n_action_steps of each generated chunk
  videos: 2
