# DP: Diffusion Policy baseline (Chi et al. 2023): DDPM with 100 training steps and a squared-cosine
# schedule, epsilon prediction, DDIM sampling with 10 steps in simulation (paper Table: Hyperparameters).
# Everything not set here is BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: dp
stages: [record, fit_trajectory, evaluate, report]
keyposes: null           # flat policy: no keyposes
keypose_predictor: null
trajectory:
  keypose: none
  head:
    name: ddpm           # 100 training steps, squared cosine, epsilon prediction
    num_train_steps: 100
    sampler: ddim
    num_inference_steps: 10  # paper: 10 in simulation
