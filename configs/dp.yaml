# DP: Diffusion Policy baseline (Chi et al. 2023): DDPM with 100 training steps and a squared-cosine
# schedule, epsilon prediction, DDIM sampling with 10 steps in simulation (paper Table: Hyperparameters).
method: dp
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, fit_trajectory, evaluate, report]
run:
  root: runs
  name: null

keypose_predictor: null

trajectory:
  keypose: none
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  network: {name: mlp, hidden_dims: [512, 512, 512]}  # paper: 1-D UNet (lands with issue 5)
  head: {name: ddpm, num_train_steps: 100, sampler: ddim, num_inference_steps: 10}
