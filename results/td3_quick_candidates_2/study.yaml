name: td3_quick_candidates_2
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
  td3_disc_gentle:
    env:
      uavs:
        action_mapping: disc
      reward:
        slope: 0.1
        midpoint: 10.0
  td3_aoa_warmup:
    td3:
      warmup_policy: aoa_follow
  td3_disc_gentle_aoa_warmup:
    td3:
      warmup_policy: aoa_follow
    env:
      uavs:
        action_mapping: disc
      reward:
        slope: 0.1
        midpoint: 10.0
compare:
- - td3_disc_gentle
  - td3_centralized
- - td3_aoa_warmup
  - td3_centralized
- - td3_disc_gentle_aoa_warmup
  - td3_centralized
- - td3_disc_gentle_aoa_warmup
  - td3_disc_gentle
