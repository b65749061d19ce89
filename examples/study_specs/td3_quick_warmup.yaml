# The heuristic warm-up candidate of the quick preset for centralized TD3 (issue 15): the replay
# buffer's warm-up transitions come from the aoa_follow controller plus Gaussian noise
# (td3.warmup_policy, td3.warmup_noise 0.3) instead of uniform random actions. td3_centralized is
# the quick preset itself (comparison's arm, so `--reuse ~/studies/comparison` copies it).
#   uav-marl study run examples/study_specs/td3_quick_warmup.yaml --out ~/studies/td3_quick_warmup \
#       --reuse ~/studies/comparison
name: td3_quick_warmup
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides:
  run: {algo: td3, mode: centralized}
arms:
  td3_centralized: {}
  td3_aoa_warmup:
    td3: {warmup_policy: aoa_follow}
compare:
  - [td3_aoa_warmup, td3_centralized]
