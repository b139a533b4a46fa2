# DP (DDPM, 100 training steps, DDIM sampling with 16 steps: the paper's real-world setting) on the
# real ALOHA rig; everything not set here is the real BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: dp
stages: [record, fit_trajectory]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none
  head: {name: ddpm, num_train_steps: 100, sampler: ddim, num_inference_steps: 16}
