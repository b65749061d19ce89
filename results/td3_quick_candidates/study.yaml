name: td3_quick_candidates
train_preset: quick
seeds:
- 0
- 1
- 2
- 3
- 4
overrides:
  run:
    algo: td3
    mode: centralized
arms:
  td3_centralized: {}
  td3_bf16_utd2x:
    td3:
      precision: bf16
      fused_optimizer: true
      update_to_data: 0.5
  td3_bf16_utd2x_disc_gentle:
    td3:
      precision: bf16
      fused_optimizer: true
      update_to_data: 0.5
    env:
      uavs:
        action_mapping: disc
      reward:
        slope: 0.1
        midpoint: 10.0
compare:
- - td3_bf16_utd2x
  - td3_centralized
- - td3_bf16_utd2x_disc_gentle
  - td3_centralized
- - td3_bf16_utd2x_disc_gentle
  - td3_bf16_utd2x
