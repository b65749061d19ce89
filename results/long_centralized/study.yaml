name: long_centralized
train_preset: quick
seeds:
- 0
- 1
- 2
- 3
- 4
overrides:
  run:
    episodes: 10000
    eval_every_episodes: 250
    checkpoint_every_episodes: 250
  td3:
    warmup_policy: uniform
    flat_update: true
    flush_denormal: true
arms:
  td3_centralized:
    run:
      algo: td3
      mode: centralized
  ppo_centralized:
    run:
      algo: ppo
      mode: centralized
compare:
- - td3_centralized
  - ppo_centralized
