# BiKC (the paper's predecessor): union merging of keyposes and a regression keypose predictor,
# with the keypose-conditioned consistency trajectory generator; low-dim observations,
# sized for a 2-core CPU: joint state + object poses, MLP networks; the generator and the keypose gap as in
# state/bikc_plus.yaml, so that the two differ only in merging and the keypose head (set here).
base: bikc_plus.yaml
method: bikc
keyposes:
  merge: {name: union}              # BiKC: straightforward merging (every keypose synchronised)
keypose_predictor:
  network: {name: mlp, hidden_dims: [256, 256, 256], step_embed_dim: 64, conditioning: concat, input_gain: false}
  head: {name: regression}   # BiKC: a deterministic keypose predictor
