run:
  algo: td3
  mode: shared
  vec_env: native
  num_worlds: 8
  episodes: 960
  eval_every_episodes: 80
  eval_episodes: 2
  checkpoint_every_episodes: 160
  keep_checkpoints: 2
  seed: 3
  torch_threads: 1
  progress: false
td3:
  learning_rate: 0.0003
  hidden_layers: 3
  hidden_units: 256
  buffer_size: 250000
  batch_size: 256
  gamma: 0.99
  n_step_returns: 1
  tau: 0.005
  max_grad_norm: 1.0
  policy_delay: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  exploration_start: 0.2
  exploration_end: 0.05
  exploration_decay: linear
  exploration_decay_fraction: 0.6
  warmup_steps: 8192
  warmup_policy: aoa_follow
  warmup_noise: 0.3
  update_to_data: 0.08333333333333333
  precision: fp32
  flat_update: false
  fused_optimizer: false
  flush_denormal: false
ppo:
  learning_rate: 3.0e-05
  hidden_layers: 3
  hidden_units: 256
  gamma: 0.99
  gae_lambda: 0.95
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  precision: fp32
  flat_update: false
  fused_optimizer: false
mappo:
  hidden_layers: 3
  hidden_units: 256
  gamma: 0.99
  share_param_critic: true
  learning_rate: 3.0e-05
  n_steps: 256
  minibatch_size: 512
  n_epochs: 10
  max_grad_norm: 0.5
  clip_epsilon: 0.2
  entropy_coef: 0.0
  critic_coef: 0.5
  loss_critic_type: l2
  lmbda: 0.95
  scale_mapping: biased_softplus_1.0
  use_tanh_normal: true
  minibatch_advantage: false
ippo:
  hidden_layers: 3
  hidden_units: 256
  gamma: 0.99
  share_param_critic: true
  learning_rate: 3.0e-05
  n_steps: 256
  minibatch_size: 512
  n_epochs: 10
  max_grad_norm: 0.5
  clip_epsilon: 0.2
  entropy_coef: 0.0
  critic_coef: 0.5
  loss_critic_type: l2
  lmbda: 0.95
  scale_mapping: biased_softplus_1.0
  use_tanh_normal: true
  minibatch_advantage: false
maddpg:
  hidden_layers: 3
  hidden_units: 256
  gamma: 0.99
  share_param_critic: true
  learning_rate: 0.0003
  buffer_size: 250000
  batch_size: 256
  update_to_data: 0.25
  warmup_steps: 8192
  tau: 0.005
  max_grad_norm: 1.0
  loss_function: l2
  delay_value: true
  use_tanh_mapping: true
  exploration_start: 0.8
  exploration_end: 0.01
  exploration_decay_fraction: 0.3333333333333333
masac:
  hidden_layers: 3
  hidden_units: 256
  gamma: 0.99
  share_param_critic: true
  learning_rate: 0.0003
  buffer_size: 250000
  batch_size: 256
  update_to_data: 0.25
  warmup_steps: 8192
  tau: 0.005
  max_grad_norm: 1.0
  loss_function: l2
  num_qvalue_nets: 2
  delay_qvalue: true
  target_entropy: auto
  discrete_target_entropy_weight: 0.2
  alpha_init: 1.0
  min_alpha: null
  max_alpha: null
  fixed_alpha: false
  scale_mapping: biased_softplus_1.0
  use_tanh_normal: true
  coupled_discrete_values: true
env:
  world:
    x_min: -400.0
    x_max: 400.0
    y_min: -600.0
    y_max: 600.0
    dt: 1.0
  hotspots:
    centres:
    - - -350.0
      - -550.0
    - - 350.0
      - 0.0
    - - -350.0
      - 550.0
    ues_per_hotspot: 10
    radius: 50.0
    ue_height: 1.5
    speed: 10.0
    heading_deg: 180.0
    ue_jitter_std: 0.0
  uavs:
    height: 100.0
    r_max: 20.0
    action_mapping: cartesian
    wind_coupling: kinematic
    mass: 2.5
    drag_coefficient: 1.0
    initial_speed: 10.0
  wind:
    constant: true
    constant_speed: 6.5
    ramp_steps: 20
    direction_deg: null
    shear: true
    shear_amplitude: 1.0
    shear_period: 180.0
    gust: true
    gust_peak: 2.5
    gust_start: 80
    gust_duration: 8
    turbulence: true
    turbulence_std: 1.5
    turbulence_alpha: 0.9
  channel:
    model: uma
    carrier_ghz: 2.0
    bandwidth_mhz: 5.0
    n_prb: 25
    tx_power_dbm: 43.0
    noise_dbm_per_mhz: -114.0
    antenna_gain_dbi: 0.0
    los: consistent
    street_width: 20.0
    building_height: 20.0
    environment_height: 1.0
    shadowing: true
    shadowing_std_los_db: null
    shadowing_std_nlos_db: null
    decorrelation_los_m: 37.0
    decorrelation_nlos_m: 50.0
    fading: true
    rician_k_db: 9.0
    fading_sampler: iid
  observation:
    history: 4
    position_source: gps
    aoa_noise_deg: 0.0
    sinr_center_db: 10.0
    sinr_halfrange_db: 40.0
    agent_id: false
  reward:
    kind: sigmoid
    slope: 0.25
    midpoint: 20.0
  episode:
    max_steps: 256
    start: random
    eval_a_starts:
    - - 0.0
      - 180.0
    - - 0.0
      - 0.0
    - - 0.0
      - -180.0
    eval_b_starts:
    - - -180.0
      - 380.0
    - - 180.0
      - 380.0
    - - -180.0
      - -380.0
    eval_wind_direction_deg: 0.0
  metrics:
    rate_threshold_mbps: 0.1
    sinr_threshold_db: -5.0
    rate_floor_mbps: 1.0e-06
