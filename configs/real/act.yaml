# ACT on the real ALOHA rig with the paper's real-world settings (its Table of ACT hyperparameters):
# chunk 100, batch 8, lr 1e-5, KL weight 10, hidden 512, 8 heads, feed-forward 3200, 4 + 7 layers,
# temporal ensembling; everything not set here is the real BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: act
stages: [record, fit_trajectory]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none
  horizon: 100
  network: {name: act_transformer, d_model: 512, nhead: 8, dim_feedforward: 3200, n_encoder_layers: 4, n_decoder_layers: 7, first_decoder_layer_only: false, dropout: 0.1}
  head: {name: cvae, latent_dim: 32, kl_weight: 10.0, inference_latent: zero}
train: {lr: 1.0e-5, batch_size: 8}
evaluate: {execution: temporal_ensemble}
