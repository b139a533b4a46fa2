# ACT: a cVAE with a transformer decoder (Zhao et al. 2023), temporal ensembling at deployment;
# low-dim observations, sized for a 2-core CPU: a small transformer (d_model 128, 2 + 3 layers; the
# paper's: 512, 4 + 7), lr 1e-4 (paper: 1e-5 over 100k steps; we train 6000, 12000 on Insertion).
# Everything not set here is BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: act
stages: [record, fit_trajectory, evaluate, report]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none
  switch_eps: null       # no keyposes, no sub-stages
  max_steps: null        # train.max_steps (6000)
  clock_steps: 0         # no clock (BiKC+'s sub-stage clock is not ACT's)
  network: {name: act_transformer, d_model: 128, nhead: 4, dim_feedforward: 512, n_encoder_layers: 2, n_decoder_layers: 3, first_decoder_layer_only: false, dropout: 0.1}
  head: {name: cvae, latent_dim: 32, kl_weight: 10.0, d_model: 128, nhead: 4, dim_feedforward: 512, n_encoder_layers: 2, inference_latent: zero}
evaluate:
  execution: temporal_ensemble   # ACT's temporal ensembling
# Insertion: 12000 steps (about 30 minutes here) instead of 6000, chosen on the tuning seeds (300 rollouts, seed 0:
# 54.3 -> 67.3; benchmarks/baseline_budgets.sh); Transfer keeps 6000 (99.3 over 3 seeds there, 12000 not measured)
task_overrides:
  insertion: [trajectory.max_steps=12000]
