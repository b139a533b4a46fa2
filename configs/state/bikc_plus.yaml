# BiKC+ on low-dim observations, sized for a 2-core CPU (about 20-30 minutes a task here). Same algorithm as
# configs/bikc_plus.yaml (Algorithm 1 with the paper's random one-step sampling and eps = 0.06); deliberate
# differences from the paper's image settings, each measured (README, "Results on this machine"; the full record in docs/results.md): joint
# state + object poses instead of the top camera (no rendering at all), MLP networks with a noise-level
# input gain (the paper: a 1-D UNet, 16x slower to train here), a fixed N = 11 consistency
# discretization, a minimum gap between bimanual keyposes, and 20000-30000 training steps (paper: 100k).
# Switch the task with task=insertion.
method: bikc_plus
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
  dart: task             # DART-style demonstrations, the task's choice: 0.01 rad on Insertion (the expert's replay
                         # drifts by a smooth offset and its recorded targets lead back; insert 53.3 -> 64.3% on the
                         # tuning seeds), 0 on Transfer (55.0 vs 66.7 over 3 seeds); the recorded actions stay the expert's own
  workers: 2

keyposes:                # paper Sec. IV-B
  # closing and min_gap: task, each task's choice. Insertion (a deliberate deviation from the paper's rule,
  # measured): the grasp keypose is the last step before the grippers begin to close (closing: start; the
  # arms at their grasp poses, the fingers open) instead of where they stop closing (the paper's "stops
  # closing", closing: stop), where the fingers have jammed on peg and socket at an opening that varies
  # (right gripper 0.33-0.87) and the keypose predictor can only guess it; min_gap 40 keeps the arm's stall,
  # detected 6-30 steps late while the fingers close, from adding a keypose. Tuning seeds, 300 rollouts a
  # training seed: insert 74.3 / 64.0 / 75.0 -> 80.3 / 73.0 / 84.0 (71.1 -> 79.1; CP 79.0); evaluation
  # seeds, 50 a training seed: 70 / 78 / 86 -> 72 / 68 / 90 (78.0 -> 76.7, within their spread). Transfer
  # Cube keeps the paper's rule (closing: stop, min_gap: 10). The paper's rule on Insertion:
  # keyposes.rules.0.closing=stop keyposes.min_gap=10.
  rules:
    - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01, closing: task}
    - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
  min_gap: task          # steps between two keyposes of one arm: 40 on Insertion, 10 elsewhere
  bimanual_min_gap: 70   # merged keyposes closer than this merge into the later one: start / grasp / handover /
                         # end on Transfer (the paper's structure) instead of 2-step micro sub-stages; 1 = none
  bimanual_merge: task   # the merged arm's part of the survivor: the task's choice, share on Insertion (each arm's
                         # own state there; measured: keypose-1 error 0.109 -> 0.033, insert 37 -> 49%), next on
                         # Transfer (share would make the left arm's grasp-stage target a pose on its way)
  identifier: {name: sim_contact}
  merge: {name: coordination}
  principles: [1, 2, 3]
  handover_max_gap: 25
  fill_gap: 5
  objects: []          # [] = the task's objects (so task=insertion needs no other change)
  surfaces: [table]

keypose_predictor:
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  # input_gain: a noise-level gain on x_t added to the output (bikc/models/networks/mlp.py); measured on
  # held-out demos (tools/diagnose.py): random-sample error 0.105 / 0.150 -> 0.025 / 0.038 per arm.
  network: {name: mlp, hidden_dims: [256, 256, 256], step_embed_dim: 64, conditioning: concat, input_gain: true}
  # s0 = s1 = 10: a fixed discretization N = 11 instead of the paper's 10 -> 160 curriculum (a deliberate
  # deviation, measured: the demonstrations are near-deterministic, and a chain of 10 intervals keeps the
  # one-step samples far tighter than one of 160 at this budget; s1: 160 is the paper's).
  head: {name: consistency, sigma_min: 0.002, sigma_max: 80.0, sigma_data: 0.5, huber_c: 0.0064, s0: 10, s1: 10, sample_sigmas: []}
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
  # task: the task's budget, 20000 steps on Transfer, 60000 on Insertion, where the generator is 512 x 3
  # (task_overrides below). 20000 on Transfer: 40000 transferred less there (77.3 vs 80.7, seed 0). Insertion,
  # tuning seeds, 300 rollouts a training seed, pooled over seeds 0-2: 20000 -> 30000 steps at 1024 x 3, BiKC+
  # 85.2 -> 91.7, CP 71.9 -> 76.9; then 1024 x 3 at 30000 -> 512 x 3 at 60000, in the same training time (16-20
  # minutes here), BiKC+ 90.7 -> 92.1, CP 76.8 -> 83.1 (docs/results.md, "How the state configs' recipe was chosen").
  max_steps: task
  encoder: {name: state, hidden_dims: [256], out_dim: 64}
  # input_gain and 20000 steps: the generator tracks the predicted keyposes closely enough for eps = 0.06
  # (the grasp keypose reached in 99 of 100 tuning rollouts, 54 with the plain MLP at 6000 steps).
  # 1024 x 3 (2.8 M parameters; 13-20 minutes to train here, 7 at 512 x 3): measured on the tuning seeds, 300
  # rollouts a training seed, the same keypose predictor per seed: Transfer 59.7 -> 81.5 (seeds 0-4),
  # Insertion 53.3 -> 71.1 (seeds 0-2), both at the same steps. On Insertion 512 x 3 at twice the steps is the
  # config (task_overrides below); 1024 x 3 at 30000 steps there: trajectory.max_steps=30000
  # 'trajectory.network.hidden_dims=[1024,1024,1024]' (train.max_steps=30000 for CP).
  network: {name: mlp, hidden_dims: [1024, 1024, 1024], step_embed_dim: 64, conditioning: concat, input_gain: true}
  # s0 = s1 = 10: a fixed discretization N = 11 instead of the paper's 10 -> 160 curriculum (a deliberate
  # deviation, measured: the demonstrations are near-deterministic, and a chain of 10 intervals keeps the
  # one-step samples far tighter than one of 160 at this budget; s1: 160 is the paper's).
  head: {name: consistency, sigma_min: 0.002, sigma_max: 80.0, sigma_data: 0.5, huber_c: 0.0064, s0: 10, s1: 10, sample_sigmas: []}
  # Beyond the paper (deployment is still Algorithm 1): the generator's sub-stages end where the reach test
  # (observed joints, per arm, eps = evaluate.eps) fires on the demonstration itself, not at the labelled
  # keypose step (6-10 steps later), so it is trained on the (state, next keypose) pairs it meets right
  # after a switch. Measured on tuning seeds (Transfer, 100 rollouts, training seeds 0 / 1): 32 / 63% ->
  # 47 / 75% (38 / 68% with chunks padded at the labelled step: switch_pad: label). null: the paper's.
  switch_eps: 0.06
  switch_pad: reach
  # Beyond the paper, each task's choice (task: Insertion 200, elsewhere 0 = none): the steps since the last
  # keypose switch, up to 200, are an input of the generator. On Insertion both arms slow almost to a stop
  # where they meet (the expert's 20-step hold) and restart slowly; without the clock, 7 of 16 failures in 100
  # tuning rollouts (seed 0) stay there until the episode ends. Tuning seeds, 300 rollouts a training seed,
  # the same keypose predictors: insert 80.3 / 73.0 / 84.0 -> 90.0 / 81.7 / 90.7 (79.1 -> 87.5). Transfer
  # (an earlier config, 3 seeds): 65.9 -> 66.3, not used there. 0: the paper's generator.
  clock_steps: task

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
  mode_threshold: 0.5    # P(m = 1) above which a keypose is in coordination mode; 0: every one, 1: none
  execution: chunk
  videos: 2            # rendered only for the videos (state policies never render)
  video_resolution: [240, 320]

# Insertion: the trajectory generator 512 x 3, trained 60000 steps (trajectory.max_steps: task), instead of
# 1024 x 3 at 30000, in the same training time; chosen on the tuning seeds by the rule fixed before the runs
# (each of BiKC+ and CP gains on its 900 pooled rollouts). CP, whose generator this is too, takes it from here;
# Transfer keeps 1024 x 3 at 20000 (512 x 3 at 40000 not measured there).
task_overrides:
  insertion: ['trajectory.network.hidden_dims=[512, 512, 512]']
