env:
  physics:
    dt: 0.001
    knee: limit
    ground_force: joint
    kg: 10000.0
    bg: 1000.0
    b1: 10.0
    b2: 10.0
    bk: 1000.0
    kk: 10000.0
    solver_iterations: 50
    gravity: 9.8
  backend: native
  terrain:
    kind: flat
    slope_deg: 0.0
    steps: []
    amplitude_m: 0.02
    wavelength_m: 0.5
    seed: 0
    start_x_m: 1.0
    length_m: 200.0
  perturbations: []
  reward:
    preset: paper
    height_weight: 0.5
    speed_weight: 0.02
    forward_weight: 1.0
    healthy_reward: 1.0
    ctrl_weight: 0.001
  n_substeps: 30
  episode_s: 1.5
  fall_height: 0.7
  init_noise: 0.0
  torque_limits:
  - 400.0
  - 400.0
  - 150.0
  - 150.0
  - 600.0
  - 600.0
  blowup_velocity: 200.0
  blowup_height: 5.0
  action_limit: 50.0
cpg:
  u0: 5.5
  beta: 2.5
  tau_hip: 0.05
  tau_adapt_hip: 0.6
  tau_distal: 0.025
  tau_adapt_distal: 0.3
  w_mutual: -2.0
  w_hip_cross: -1.0
  w_hip_to_distal: -1.0
  integrator: euler
  learnable: []
actor:
  preset: random_small
  gains: null
  random_scale: 0.5
  seed: 0
  learn_w_act: false
  w_act: null
  w_act_entries: all
  w_act_bound: null
  gain_box: 10.0
critic:
  kind: ngnet
  features:
  - hip_z
  - hip_vel
  - theta
  - dtheta
  - contact
  - action_delta_flexor
  ngnet:
    max_units: 100
    solver: recursive
    schedule: annealed
    lam: 0.999
    a: 1.0
    c: 0.0
    lam_start: 0.99
    tau: 2000.0
    alpha: 0.1
    var_floor: 0.0001
    ridge_every: 10
    init_width: 1.0
    sigma2_init: 0.001
    sigma2_floor: 0.0001
    new_unit_weight: 1.0
    production: fixed
    produce_distance: 1.0
    produce_error: 0.05
    delete_threshold: 0.01
    delete_patience: 1000
    dtype: float64
algo:
  name: cpg_actor_critic
  episodes: 8
  gamma: 0.985
  nstep: 10
  noise_sigma: 0.5
  noise_decay: 1.0
  noise_min: 0.1
  noise_corr: 0.0
  noise_antithetic: false
  exploration: action
  actor_lr: 0.1
  w_act_lr_scale: 1.0
  step_after_walk: 0.3
  noise_after_walk: 1.0
  episode_s_after_walk: 0.0
  optimizer: adam
  grad_normalize: mean
  grad_at: executed
  actor_signal: advantage
  baseline: critic
  critic_warmup: 0
  episodes_per_update: 1
  rollout_batch: 1
  natural_step: 0.1
  fisher_damping: 0.001
  nac_critic: ngnet
  nac_window: 0
  eval_every: 2
  eval_min_gap: 10
  result_every: 100
  result_rank: sum
  settle_after: 20
  stop_when_settled: true
  stop_on_walk: false
  checkpoint_every: 4
criterion:
  duration_s: 2.0
  window_s: 1.0
  min_speed: 0.3
  max_speed: 3.0
  max_thigh_rad: 1.5707963267948966
  min_touchdowns: 1
logger:
  backend: none
  project: cpgrl
  wandb_mode: offline
  video: true
video:
  enabled: false
  fps: 25.0
  seconds: 8.0
  width: 320
  height: 240
  format: gif
evaluation:
  long_s: 1.0
  push_time_s: 5.0
  push_duration_s: 0.1
  push_impulses_ns:
  - 20.0
seed: 0
resume: false
torch_threads: 1
