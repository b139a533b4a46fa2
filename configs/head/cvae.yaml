# ACT's cVAE head; its network must decode a latent (use network=@configs/network/act_transformer.yaml).
name: cvae
latent_dim: 32
kl_weight: 10.0
inference_latent: zero
