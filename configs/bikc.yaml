# BiKC (the conference version, Yu et al. 2024): keyposes merged straightforwardly (the union of both
# arms' keypose steps) and a deterministic keypose predictor. Everything not set here is BiKC+'s
# (bikc_plus.yaml).
base: bikc_plus.yaml
method: bikc
keyposes:
  merge: {name: union}              # BiKC: the union of both arms' keypose steps
keypose_predictor:
  head:
    name: regression   # BiKC: a deterministic keypose predictor
