# ACT: a cVAE with a transformer decoder (Zhao et al. 2023), temporal ensembling at deployment;
# low-dim observations, sized for a 2-core CPU: a small transformer (d_model 128, 2 + 3 layers; the
# paper's: 512, 4 + 7), lr 1e-4 (paper: 1e-5 over 100k steps; we train 6000).
method: act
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
  network: {name: act_transformer, d_model: 128, nhead: 4, dim_feedforward: 512, n_encoder_layers: 2, n_decoder_layers: 3, first_decoder_layer_only: false, dropout: 0.1}
  head: {name: cvae, latent_dim: 32, kl_weight: 10.0, d_model: 128, nhead: 4, dim_feedforward: 512, n_encoder_layers: 2, inference_latent: zero}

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
  execution: temporal_ensemble   # ACT's temporal ensembling
  videos: 2            # rendered only for the videos (state policies never render)
  video_resolution: [240, 320]
