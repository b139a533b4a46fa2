# CP (no keyposes) on the real ALOHA rig: everything not set here is the real BiKC+'s (bikc_plus.yaml):
# cameras, image size, two-step sampling, training.
base: bikc_plus.yaml
method: cp
stages: [record, fit_trajectory]
keyposes: null           # flat policy: no keyposes
keypose_predictor: null
trajectory:
  keypose: none
