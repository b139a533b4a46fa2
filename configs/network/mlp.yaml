name: mlp
hidden_dims: [256, 256, 256]
step_embed_dim: 128
