# BiKC+ with a flow-matching (rectified-flow) head at both levels instead of the consistency heads:
# the worked plugin example (plugins/flow_matching.py; the paper's Sec. VII-B names flow matching as
# future work). Sampling steps can be changed after training: tools/eval.py --sampling steps=1.
# Low-dim observations, sized for a 2-core CPU; everything not set here is BiKC+'s (bikc_plus.yaml).
base: bikc_plus.yaml
method: bikc_flow
keypose_predictor:
  network: {name: mlp, hidden_dims: [256, 256, 256], step_embed_dim: 64, input_gain: false}
  head: {name: flow_matching, steps: 4, time_sampling: uniform}   # plugins/flow_matching.py
  max_steps: null        # train.max_steps (6000)
trajectory:
  max_steps: null
  clock_steps: 0         # BiKC+'s sub-stage clock on Insertion is not measured with this head
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64, input_gain: false}   # 16x faster than a small UNet on CPU
  head: {name: flow_matching, steps: 4, time_sampling: uniform}   # plugins/flow_matching.py
