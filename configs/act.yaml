# ACT (Zhao et al. 2023): a cVAE over action chunks with a transformer encoder-decoder; KL weight 10,
# latent 32, z = 0 at inference. Paper Table (ACT): hidden 512, 8 heads, feed-forward 3200, 4 encoder
# and 7 decoder layers. All 7 decoder layers are used (first_decoder_layer_only: false); the original
# ACT code uses only the first by mistake. Chunk 16 here to match the other methods (the paper's real-
# robot ACT uses 100).
# Everything not set here is BiKC+'s (bikc_plus.yaml): the same encoder, data, training and evaluation.
base: bikc_plus.yaml
method: act
stages: [record, fit_trajectory, evaluate, report]
keyposes: null           # flat policy: no keyposes
keypose_predictor: null
trajectory:
  keypose: none
  network: {name: act_transformer, d_model: 512, nhead: 8, dim_feedforward: 3200, n_encoder_layers: 4, n_decoder_layers: 7, first_decoder_layer_only: false, dropout: 0.1}
  head: {name: cvae, latent_dim: 32, kl_weight: 10.0, inference_latent: zero}
train:
  lr: 1.0e-5             # paper Table (ACT): 1e-5
evaluate:
  execution: temporal_ensemble   # ACT's temporal ensembling (Zhao et al. 2023); 'chunk' executes n_action_steps
