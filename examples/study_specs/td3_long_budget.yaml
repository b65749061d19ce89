# Is centralized TD3's missed time-to-target (issue 15) a question of budget? On the quick preset
# its eval-b R_fair creeps up from about 16.1 at episode 400 to 16.3-16.7 at 960, short of the
# target (95% of hover_oracle's, 17.0) on 4 of 5 seeds (results/comparison_2). This study trains
# the same arm for 2.5x the quick budget, 2400 episodes, with the fastest update this CPU has:
# bf16 + fused Adam + subnormals flushed, 2.09x stock SB3's updates/s (BENCHMARKS.md). The
# td3_update study found no clear difference in learning between bf16 and fp32 over 5 seeds, and
# the flush leaves the parameters bit for bit the same. Otherwise the arm is the comparison
# study's td3_centralized. On CPUs without AMX / AVX-512 BF16 drop the td3 line: the fp32 update
# takes about twice as long.
#   uav-marl study run examples/study_specs/td3_long_budget.yaml --out ~/studies/td3_long_budget
name: td3_long_budget
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides:
  run: {algo: td3, mode: centralized, episodes: 2400}
  td3: {precision: bf16, fused_optimizer: true, flush_denormal: true}
arms:
  td3_centralized_fast: {}
compare: []
