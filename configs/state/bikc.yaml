# BiKC (the paper's predecessor): union merging of keyposes and a regression keypose predictor,
# with the keypose-conditioned consistency trajectory generator; low-dim observations,
# sized for a 2-core CPU: joint state + object poses, MLP networks; the generator recipe and the keypose gap as
# in state/bikc_plus.yaml, so that the two differ only in merging and the keypose head (set here), but the
# generator 512 x 3 wide, the width BiKC was measured at (BiKC+'s 1024 x 3 is not measured for BiKC yet).
base: bikc_plus.yaml
method: bikc
keyposes:
  merge: {name: union}              # BiKC: straightforward merging (every keypose synchronised)
keypose_predictor:
  network: {name: mlp, hidden_dims: [256, 256, 256], step_embed_dim: 64, conditioning: concat, input_gain: false}
  head: {name: regression}   # BiKC: a deterministic keypose predictor
trajectory:
  network: {hidden_dims: [512, 512, 512]}
  clock_steps: 0         # BiKC+'s sub-stage clock on Insertion is not measured for BiKC
  # task: BiKC+'s generator budget, 20000 steps on Transfer, 60000 on Insertion; on Insertion chosen for BiKC
  # on the tuning seeds (300 rollouts, seed 0; benchmarks/baseline_budgets.sh, two rounds): 20000 steps 52.0,
  # 30000 62.7, 60000 85.0 (17.5 minutes here; a 512 x 3 generator trains about 2x faster than 1024 x 3)
  max_steps: task
