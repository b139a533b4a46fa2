# CP: Consistency Policy (no keyposes), the paper's ablation; low-dim observations,
# sized for a 2-core CPU: joint state + object poses, MLP networks, 6000 steps (more made its one-step
# samples scatter more and its rollouts worse; see the README's "Results on this machine").
# Everything not set here is BiKC+'s (bikc_plus.yaml): the same data, encoder, head and evaluation.
base: bikc_plus.yaml
method: cp
stages: [record, fit_trajectory, evaluate, report]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none          # a flat policy: no keypose condition
  switch_eps: null       # no keyposes, no sub-stages
  max_steps: null        # train.max_steps (6000)
  network: {name: mlp, input_gain: false}
