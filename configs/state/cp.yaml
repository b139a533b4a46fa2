# CP: Consistency Policy (no keyposes), the paper's ablation; low-dim observations,
# sized for a 2-core CPU: joint state + object poses, MLP networks. The generator is BiKC+'s own
# (bikc_plus.yaml: the MLP with the noise-level input gain, 1024 x 3 on Transfer, 512 x 3 on Insertion, the
# same head), trained the same steps (20000 on Transfer, 60000 on Insertion), so the two methods differ only in
# the keyposes. Measured, 3 training seeds, 50 evaluation seeds (expert revision 2): Transfer 94.7; Insertion
# 87.3 with the 1024 x 3 generator at 30000 steps. The earlier CP recipe (512 x 3, no input gain, 6000 steps)
# gave 45.3 and 6.0 on revision 1, and collapses at 1024 x 3 (0.3% on Transfer's tuning seeds). See
# docs/results.md, "A wider trajectory generator" and "On Insertion, a 512 x 3 generator trained 60000 steps".
# Everything not set here is BiKC+'s: the same data, encoder, head and evaluation.
base: bikc_plus.yaml
method: cp
stages: [record, fit_trajectory, evaluate, report]
keyposes: null
keypose_predictor: null
trajectory:
  keypose: none          # a flat policy: no keypose condition
  switch_eps: null       # no keyposes, no sub-stages
  max_steps: null        # train.max_steps: CP has one level
  clock_steps: 0         # not BiKC+'s sub-stage clock (a flat policy's would be the episode clock; measured as a variant)
train:
  max_steps: task        # BiKC+'s generator budget: 20000 on Transfer, 60000 on Insertion (the earlier recipe: 6000)
