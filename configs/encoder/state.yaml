# Low-dim observations (normalized qpos, plus object poses with use_object_state: true).
name: state
hidden_dims: [256]
out_dim: 128
