name: td3_update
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
  td3_centralized_bf16:
    td3:
      precision: bf16
      fused_optimizer: true
compare:
- - td3_centralized_bf16
  - td3_centralized
