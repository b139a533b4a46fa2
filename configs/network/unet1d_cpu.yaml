# The conditional 1-D UNet with FiLM at CPU size (the paper's is 256-512-1024; this one has about 1/16
# of its parameters and trains ~10x slower than the state configs' MLP on 2 cores).
name: unet1d
down_dims: [64, 128, 256]
kernel_size: 5
n_groups: 8
step_embed_dim: 64
keypose_embed_dim: 64
