# DP: Diffusion Policy baseline (Chi et al. 2023): DDPM with 100 training steps and a squared-cosine
# schedule, epsilon prediction, DDIM sampling with 10 steps in simulation (paper Table: Hyperparameters).
method: dp
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, fit_trajectory, evaluate, report]
run:
  root: runs           # run folders: runs/<task>/<method>/<time>
  name: null           # default: the start time
task:                  # swap tasks with task=@configs/task/insertion.yaml
  name: transfer_cube
  cameras: [top]
  resolution: [240, 320]   # the paper's DownRes of its 480x640 top camera
  render_quality: fast     # shadows and multisampling off (same setting for recording and evaluation)
data:
  path: null             # an existing dataset (e.g. from tools/import_aloha.py); null: record demos
  root: data
  episodes: 50           # the paper trains on 50 scripted demonstrations per task
  episodes_per_shard: 10
  noise: 0.0
  workers: 2

keyposes: null         # flat policy: no keyposes

keypose_predictor: null

trajectory:
  keypose: none
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  network: {name: mlp, hidden_dims: [512, 512, 512]}  # paper: 1-D UNet (lands with issue 5)
  head: {name: ddpm, num_train_steps: 100, sampler: ddim, num_inference_steps: 10}
