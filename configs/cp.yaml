# CP: Consistency Policy, the paper's no-keypose ablation (Sec. V): a flat consistency trajectory
# generator conditioned on observations only.
method: cp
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
  head: {name: consistency}
