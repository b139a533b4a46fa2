# BiKC (the conference version, Yu et al. 2024): keyposes merged straightforwardly (the union of both
# arms' keypose steps; merging lands with issue 4) and a deterministic keypose predictor.
method: bikc
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, label, fit_keypose, fit_trajectory, evaluate, report]
run:
  root: runs
  name: null

keypose_predictor:
  network: {name: mlp, hidden_dims: [256, 256, 256]}  # paper: 1-D UNet (lands with issue 5)
  head: {name: regression}
  mode_loss_weight: 1.0

trajectory:
  keypose: next
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  network: {name: mlp, hidden_dims: [512, 512, 512]}
  head: {name: consistency}
