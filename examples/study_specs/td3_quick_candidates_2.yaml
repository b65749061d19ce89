# The second round of quick-preset candidates for centralized TD3 (issue 15). Round one
# (td3_quick_candidates.yaml, results/td3_quick_candidates/) found bf16 + update-to-data 0.5 + the
# disc action mapping + the gentler sigmoid better than the quick preset, P = 0.78 [0.52, 0.96],
# but bf16 cannot be a default (slower on CPUs without AMX / AVX-512 BF16) and twice the updates
# alone did nothing (P = 0.46). This round measures the changes a preset could adopt on any CPU:
# the disc mapping with the gentler sigmoid (slope 0.1, midpoint 10) alone, the aoa_follow
# warm-up (td3.warmup_policy, noise 0.3) alone, and both. td3_centralized is the quick preset
# as it was then, with the uniform warm-up (the first comparison study's arm, so `--reuse
# ~/studies/comparison` copies it). The quick preset adopted the aoa_follow warm-up on this
# study's result: td3_aoa_warmup is today's quick preset.
# Decision rule, fixed before the results: `quick` adopts an arm when its final R_fair beats the
# quick preset with P(arm > quick)'s 95% interval above 0.5, or when it reaches the time-to-target
# on at least 3 of the 5 seeds (the quick preset: 0/5) with a final R_fair interval overlapping or
# above the quick preset's; when two arms qualify, the simpler change (fewer fields).
#   uav-marl study run examples/study_specs/td3_quick_candidates_2.yaml --out ~/studies/td3_quick_candidates_2 \
#       --reuse ~/studies/comparison
name: td3_quick_candidates_2
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides:
  run: {algo: td3, mode: centralized}
  td3: {warmup_policy: uniform}  # the quick preset as it was then (it now has the aoa_follow warm-up)
arms:
  td3_centralized: {}
  td3_disc_gentle:
    env:
      uavs: {action_mapping: disc}
      reward: {slope: 0.1, midpoint: 10.0}
  td3_aoa_warmup:
    td3: {warmup_policy: aoa_follow}
  td3_disc_gentle_aoa_warmup:
    td3: {warmup_policy: aoa_follow}
    env:
      uavs: {action_mapping: disc}
      reward: {slope: 0.1, midpoint: 10.0}
compare:
  - [td3_disc_gentle, td3_centralized]
  - [td3_aoa_warmup, td3_centralized]
  - [td3_disc_gentle_aoa_warmup, td3_centralized]
  - [td3_disc_gentle_aoa_warmup, td3_disc_gentle]
