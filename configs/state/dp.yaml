# DP: Diffusion Policy (DDPM, 100 training steps, DDIM-10 sampling); low-dim observations,
# sized for a 2-core CPU: joint state + object poses, an MLP with a noise-level input gain, 20000 steps.
# Everything not set here is BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: dp
stages: [record, fit_trajectory, evaluate, report]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none
  switch_eps: null       # no keyposes, no sub-stages
  max_steps: 20000       # 41% transfer on tuning seeds against 18% at 6000 steps
  # input_gain: epsilon prediction needs a near-identity map of x_t at high noise; without it the MLP's
  # DDIM chunks were 0.15 MSE off the demonstrations and DP never lifted the cube (0% -> 18% on tuning seeds)
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64, conditioning: concat, input_gain: true}
  head: {name: ddpm, num_train_steps: 100, sampler: ddim, num_inference_steps: 10}   # paper: DDIM 10 steps in sim
