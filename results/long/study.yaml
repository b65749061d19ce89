name: long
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
  td3_shared:
    run:
      algo: td3
      mode: shared
    td3:
      update_to_data: 0.08333333333333333
  ppo_shared:
    run:
      algo: ppo
      mode: shared
    ppo:
      batch_size: 1536
compare:
- - td3_centralized
  - ppo_centralized
- - td3_shared
  - ppo_shared
- - td3_centralized
  - td3_shared
- - ppo_centralized
  - ppo_shared
