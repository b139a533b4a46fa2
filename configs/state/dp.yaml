# DP: Diffusion Policy (DDPM, 100 training steps, DDIM-10 sampling); low-dim observations,
# sized for a 2-core CPU: joint state + object poses, an MLP with a noise-level input gain, 80000 steps
# (120000 on Insertion).
# Everything not set here is BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: dp
stages: [record, fit_trajectory, evaluate, report]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none
  switch_eps: null       # no keyposes, no sub-stages
  clock_steps: 0         # no clock (BiKC+'s sub-stage clock is not DP's)
  # 80000 steps, 120000 on Insertion (the MLP trains about 3x faster than BiKC+'s generator: 23 and 30 minutes
  # here), chosen on the tuning seeds (300 rollouts, seed 0; benchmarks/baseline_budgets.sh, two rounds):
  # Transfer 20000 76.7, 40000 86.3, 80000 95.0; Insertion 20000 38.3, 30000 70.0, 60000 83.7, 120000 90.0
  # (drops 38 -> 1.3%). Earlier: 6000 18%, 20000 41%.
  max_steps: 80000
  # input_gain: epsilon prediction needs a near-identity map of x_t at high noise; without it the MLP's
  # DDIM chunks were 0.15 MSE off the demonstrations and DP never lifted the cube (0% -> 18% on tuning seeds)
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64, conditioning: concat, input_gain: true}
  head: {name: ddpm, num_train_steps: 100, sampler: ddim, num_inference_steps: 10}   # paper: DDIM 10 steps in sim
  # At 20000 steps (tuning seeds, 300 rollouts, seed 0 of expert revision 2): DDIM-10 76.7, DDIM-100
  # (--sampling num_inference_steps=100) 88.0, DDPM-100 (--sampling sampler=ddpm) 89.0; trailing DDIM steps
  # (--sampling timestep_spacing=trailing) 77.0; a 1024 x 3 network 80.3. The paper's 10 steps stay the config.
task_overrides:
  insertion: [trajectory.max_steps=120000]
