# Does PPO learn the same with its flat bf16 update (issue 23, point 2)? Centralized PPO on the
# quick preset with SB3's fp32 update (ppo_centralized: the comparison study's arm, so `--reuse` of
# a comparison study copies its trials) against the flat update with bf16 hidden-to-hidden layers
# and fused Adam (ppo.precision bf16, ppo.fused_optimizer), 5 seeds. Equivalence reads as: the IQM
# intervals overlap and P(bf16 > fp32)'s interval contains 0.5.
# bf16 pays only on CPUs with bf16 matmul units (AMX / AVX-512 BF16): on one without them, such as
# the Skylake-SP this was written on, the bf16 arm's trials take about twice as long as the fp32
# ones (BENCHMARKS.md, "PPO update: fp32 against bf16").
#   uav-marl study run examples/study_specs/ppo_update.yaml --out ~/studies/ppo_update \
#       --reuse ~/studies/comparison_2
name: ppo_update
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides:
  run: {algo: ppo, mode: centralized}
arms:
  ppo_centralized: {}
  ppo_centralized_bf16:
    ppo: {precision: bf16, fused_optimizer: true}
compare:
  - [ppo_centralized_bf16, ppo_centralized]
