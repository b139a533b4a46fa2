# CP: Consistency Policy (no keyposes), the paper's ablation; low-dim observations,
# sized for a 2-core CPU: joint state + object poses, MLP networks, 6000 steps (more made its one-step
# samples scatter more and its rollouts worse; see the README's "Results on this machine").
method: cp
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, fit_trajectory, evaluate, report]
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

keyposes: null

keypose_predictor: null

trajectory:
  keypose: none
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  use_object_state: true
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64, conditioning: concat}
  # s0 = s1 = 10: a fixed discretization N = 11 instead of the paper's 10 -> 160 curriculum (a deliberate
  # deviation, measured: the demonstrations are near-deterministic, and a chain of 10 intervals keeps the
  # one-step samples far tighter than one of 160 at this budget; s1: 160 is the paper's).
  head: {name: consistency, sigma_min: 0.002, sigma_max: 80.0, sigma_data: 0.5, huber_c: 0.0064, s0: 10, s1: 10, sample_sigmas: []}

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
