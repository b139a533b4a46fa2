# CP: Consistency Policy, the paper's no-keypose ablation (Sec. V): a flat consistency trajectory
# generator conditioned on observations only. Everything not set here is BiKC+'s (bikc_plus.yaml):
# the same encoder, UNet, consistency head, training and evaluation.
base: bikc_plus.yaml
method: cp
stages: [record, fit_trajectory, evaluate, report]
keyposes: null           # flat policy: no keyposes
keypose_predictor: null
trajectory:
  keypose: none
