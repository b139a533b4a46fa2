# BiKC+ (paper: Sec. IV): a keypose predictor (consistency keypose head + MLP mode head) and a
# keypose-conditioned consistency trajectory generator. Reads top to bottom; override any key with
# `key=value`, or swap a whole component with `trajectory.head=@configs/head/ddpm.yaml`.
method: bikc_plus
seed: 0
plugins: []            # extra plugin modules to import (files in plugin_dirs are loaded by themselves)
plugin_dirs: [plugins]
# The pipeline, in order. Each stage lands with its issue; until then fit.py stops at it with
# "not implemented yet: <stage>".
stages: [record, label, fit_keypose, fit_trajectory, evaluate, report]
run:
  root: runs           # run folders: runs/<task>/<method>/<time>
  name: null           # default: the start time
task:                  # swap tasks with task=@configs/task/insertion.yaml
  name: transfer_cube
  cameras: [top]
  resolution: [240, 320]   # the paper's DownRes of its 480x640 top camera
  render_quality: fast     # shadows and multisampling off (same setting for recording and evaluation)
data:
  path: null             # an existing dataset (e.g. from tools/import_aloha.py); null: record demos
  root: data
  episodes: 50           # the paper trains on 50 scripted demonstrations per task
  episodes_per_shard: 10
  noise: 0.0
  workers: 2

keyposes:              # paper Sec. IV-B; per-task presets: keyposes=@configs/keyposes/insertion.yaml
  rules:
    - {name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01}
    - {name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}
  min_gap: 10
  identifier: {name: sim_contact}   # or vlm (a chat-completions endpoint), or gripper (proprioceptive)
  merge: {name: coordination}       # BiKC+'s coordination-driven merging
  principles: [1, 2, 3]
  handover_max_gap: 25
  fill_gap: 5
  objects: [cube]
  surfaces: [table]

keypose_predictor:
  # The paper uses a 1-D UNet for both levels (Sec. IV-E); it lands with the learning stack (issue 5).
  # Until then the small conditional MLP is the only registered network.
  network: {name: mlp, hidden_dims: [256, 256, 256]}
  head:
    name: consistency  # paper appendix A: Karras discretization, s0=10 -> s1=160 curriculum
    sigma_min: 0.002
    sigma_max: 80.0
    sigma_data: 0.5
    huber_c: 0.0064
  mode_loss_weight: 1.0  # beta in L_k + beta * L_m

trajectory:
  keypose: next        # trained on k_{j+1}, the keypose it is given at deployment (GUIDE.md §7)
  horizon: 16          # H_a
  n_action_steps: 8
  obs_horizon: 2       # H_o
  network: {name: mlp, hidden_dims: [512, 512, 512]}
  head:
    name: consistency
    sigma_min: 0.002
    sigma_max: 80.0
    sigma_data: 0.5
    huber_c: 0.0064
