# ACT (Zhao et al. 2023): a cVAE over action chunks with a transformer encoder-decoder; KL weight 10,
# latent 32, z = 0 at inference. Paper Table (ACT): hidden 512, 8 heads, feed-forward 3200, 4 encoder
# and 7 decoder layers. All 7 decoder layers are used (first_decoder_layer_only: false); the original
# ACT code uses only the first by mistake. Chunk 16 here to match the other methods (the paper's real-
# robot ACT uses 100).
method: act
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

trajectory:
  keypose: none
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  encoder: {name: resnet18, width: 64, crop_ratio: 0.92, feature_dim: 256, use_state: true}  # from scratch, GroupNorm
  network: {name: act_transformer, d_model: 512, nhead: 8, dim_feedforward: 3200, n_encoder_layers: 4, n_decoder_layers: 7, first_decoder_layer_only: false, dropout: 0.1}
  head: {name: cvae, latent_dim: 32, kl_weight: 10.0, inference_latent: zero}

train:                 # paper Sec. IV-E / appendix C
  batch_size: 64
  lr: 1.0e-5           # paper Table (ACT): 1e-5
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
  execution: temporal_ensemble   # ACT's temporal ensembling (Zhao et al. 2023); 'chunk' executes n_action_steps
  videos: 2
