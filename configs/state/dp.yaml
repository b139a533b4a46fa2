# DP: Diffusion Policy (DDPM, 100 training steps, DDIM-10 sampling); low-dim observations,
# sized for a 2-core CPU: joint state + object poses, an MLP with a noise-level input gain, 20000 steps.
method: dp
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
  max_steps: 20000       # 41% transfer on tuning seeds against 18% at 6000 steps
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  # input_gain: epsilon prediction needs a near-identity map of x_t at high noise; without it the MLP's
  # DDIM chunks were 0.15 MSE off the demonstrations and DP never lifted the cube (0% -> 18% on tuning seeds)
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64, conditioning: concat, input_gain: true}
  head: {name: ddpm, num_train_steps: 100, sampler: ddim, num_inference_steps: 10}   # paper: DDIM 10 steps in sim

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
