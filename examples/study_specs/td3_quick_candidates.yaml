# Candidate changes of the quick preset for centralized TD3 (issue 15), measured over seeds
# before any is adopted. td3_centralized is the quick preset as it was then, with the uniform
# warm-up (the first comparison study's arm, so `--reuse ~/studies/comparison` copies it); the
# others add, in turn, twice the gradient
# updates per transition in the bf16 update (about the fp32 arm's wall-clock), then the disc
# action mapping and the gentler sigmoid (slope 0.1, midpoint 10) of BENCHMARKS.md.
#   uav-marl study run examples/study_specs/td3_quick_candidates.yaml --out ~/studies/td3_quick_candidates \
#       --reuse ~/studies/comparison
name: td3_quick_candidates
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides:
  run: {algo: td3, mode: centralized}
  td3: {warmup_policy: uniform}  # the quick preset as it was then (it now has the aoa_follow warm-up)
arms:
  td3_centralized: {}
  td3_bf16_utd2x:
    td3: {precision: bf16, fused_optimizer: true, update_to_data: 0.5}
  td3_bf16_utd2x_disc_gentle:
    td3: {precision: bf16, fused_optimizer: true, update_to_data: 0.5}
    env:
      uavs: {action_mapping: disc}
      reward: {slope: 0.1, midpoint: 10.0}
compare:
  - [td3_bf16_utd2x, td3_centralized]
  - [td3_bf16_utd2x_disc_gentle, td3_centralized]
  - [td3_bf16_utd2x_disc_gentle, td3_bf16_utd2x]
