# BiKC+ with a flow-matching (rectified-flow) head at both levels instead of the consistency heads:
# the worked plugin example (plugins/flow_matching.py; flow matching is the paper's future work,
# Sec. VII-B). The paper's image settings otherwise (bikc_plus.yaml); configs/state/bikc_flow.yaml is
# the CPU variant.
base: bikc_plus.yaml
method: bikc_flow
keypose_predictor:
  head:
    name: flow_matching  # plugins/flow_matching.py: rectified flow, Euler sampling
    steps: 4
    time_sampling: uniform
trajectory:
  head:
    name: flow_matching
    steps: 4
    time_sampling: uniform
