# The long study's centralized PPO arm alone (issue 23): 10^4 episodes, 5 seeds, the `long`
# preset's settings, so its trials train exactly as `long_centralized`'s and `long`'s
# ppo_centralized trials do and `--reuse` copies them. A PPO trial takes about half an hour on one
# core, so the arm finishes within a session; the TD3 arm's trials take hours each. Run it, then
# archive what finished (the archive is what outlives the machine):
#   uav-marl study run examples/study_specs/long_ppo_centralized.yaml \
#       --out ~/studies/long_ppo_centralized --max-concurrent 2
#   uav-marl study run long_centralized --out ~/studies/long_centralized \
#       --reuse ~/studies/long_ppo_centralized
#   uav-marl study archive ~/studies/long_centralized results/long_centralized
name: long_ppo_centralized
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides:
  run: {episodes: 10000, eval_every_episodes: 250, checkpoint_every_episodes: 250}
  td3: {warmup_policy: uniform, flat_update: true, flush_denormal: true}
arms:
  ppo_centralized:
    run: {algo: ppo, mode: centralized}
compare: []
