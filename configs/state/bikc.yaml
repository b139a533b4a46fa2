# BiKC (the paper's predecessor): union merging of keyposes and a regression keypose predictor,
# with the keypose-conditioned consistency trajectory generator; low-dim observations,
# sized for a 2-core CPU: joint state + object poses, MLP networks; the generator and the keypose gap as in
# state/bikc_plus.yaml, so that the two differ only in merging and the keypose head.
method: bikc
seed: 0
plugins: []
plugin_dirs: [plugins]
stages: [record, label, fit_keypose, fit_trajectory, evaluate, report]
run:
  root: runs
  name: null
task:
  name: transfer_cube
  cameras: []            # state only: nothing is rendered while recording or evaluating
  render_quality: fast
data:
  path: null
  root: data
  episodes: 50           # as in the paper
  episodes_per_shard: 10
  noise: 0.0
  workers: 2

keyposes:                # paper Sec. IV-B
  rules:
    - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01}
    - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
  min_gap: 10
  bimanual_min_gap: 70   # merged keyposes closer than this merge into the later one: start / grasp / handover /
                         # end on Transfer (the paper's structure) instead of 2-step micro sub-stages; 1 = none
  identifier: {name: sim_contact}
  merge: {name: union}              # BiKC: straightforward merging (every keypose synchronised)
  principles: [1, 2, 3]
  handover_max_gap: 25
  fill_gap: 5
  objects: []          # [] = the task's objects (so task=insertion needs no other change)
  surfaces: [table]

keypose_predictor:
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  network: {name: mlp, hidden_dims: [256, 256, 256], step_embed_dim: 64, conditioning: concat}
  head: {name: regression}   # BiKC: a deterministic keypose predictor
  mode_loss_weight: 1.0
  mode_hidden: 256
  obs_horizon: 2
  use_object_state: true
  max_steps: 20000      # the keypose predictor keeps improving to 20k steps (4-5 min here)

trajectory:
  keypose: next
  horizon: 16
  n_action_steps: 8
  obs_horizon: 2
  use_object_state: true
  max_steps: 20000
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  # input_gain and 20000 steps: the generator tracks the predicted keyposes closely enough for eps = 0.06
  # (the grasp keypose reached in 99 of 100 tuning rollouts, 54 with the plain MLP at 6000 steps)
  network: {name: mlp, hidden_dims: [512, 512, 512], step_embed_dim: 64, conditioning: concat, input_gain: true}
  # s0 = s1 = 10: a fixed discretization N = 11 instead of the paper's 10 -> 160 curriculum (a deliberate
  # deviation, measured: the demonstrations are near-deterministic, and a chain of 10 intervals keeps the
  # one-step samples far tighter than one of 160 at this budget; s1: 160 is the paper's).
  head: {name: consistency, sigma_min: 0.002, sigma_max: 80.0, sigma_data: 0.5, huber_c: 0.0064, s0: 10, s1: 10, sample_sigmas: []}

train:
  batch_size: 64
  lr: 1.0e-4
  weight_decay: 1.0e-6
  warmup_steps: 200
  max_steps: 6000
  grad_clip: 1.0
  val_every_steps: 1000
  val_episodes: 5
  num_workers: 0        # low-dim batches come from memory (no loader processes needed)
  ema: true

evaluate:
  episodes: 50
  seeds: 1             # one block of 50 on CPU (paper: 3 blocks); override evaluate.seeds=3
  workers: 2
  batch_size: 1
  checkpoint: last
  eps: 0.06            # paper: 0.06 in simulation
  mode_threshold: 0.5
  execution: chunk
  videos: 2            # rendered only for the videos (state policies never render)
  video_resolution: [240, 320]
