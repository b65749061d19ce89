name: td3_long_budget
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
    episodes: 2400
  td3:
    precision: bf16
    fused_optimizer: true
    flush_denormal: true
arms:
  td3_centralized_fast: {}
compare: []
