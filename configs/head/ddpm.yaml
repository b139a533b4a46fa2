# Diffusion Policy's DDPM head: 100 training steps, squared cosine, epsilon prediction, DDIM x10 in sim.
name: ddpm
num_train_steps: 100
sampler: ddim
num_inference_steps: 10
