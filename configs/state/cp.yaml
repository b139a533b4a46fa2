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
  # 512 x 3, not BiKC+'s 1024 x 3: with this recipe (no input gain, 6000 steps) CP collapses at 1024 x 3 (0.3%
  # against 41.7% on Transfer's tuning seeds, seed 0). With input_gain: true and max_steps: 20000 at 1024 x 3 it
  # gives 71.8 on the tuning seeds and 80.7 on the evaluation seeds (Transfer, seeds 0-2; BiKC+ 81.6 and 90.0;
  # the README's "A wider trajectory generator"); not the config: Insertion is not measured with it
  network: {name: mlp, hidden_dims: [512, 512, 512], input_gain: false}
