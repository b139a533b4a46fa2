# Conditional 1-D UNet with FiLM (paper: 256-512-1024, kernel 5, 8 groups, embeddings 128).
name: unet1d
down_dims: [256, 512, 1024]
kernel_size: 5
n_groups: 8
step_embed_dim: 128
keypose_embed_dim: 128
