name: marl_on_policy
train_preset: quick
seeds:
- 0
- 1
- 2
- 3
- 4
overrides: {}
arms:
  mappo:
    run:
      framework: benchmarl
      algo: mappo
      mode: shared
  ippo:
    run:
      framework: benchmarl
      algo: ippo
      mode: shared
  ppo_centralized:
    run:
      algo: ppo
      mode: centralized
  ppo_shared:
    run:
      algo: ppo
      mode: shared
    ppo:
      batch_size: 1536
compare:
- - mappo
  - ippo
- - mappo
  - ppo_shared
- - ippo
  - ppo_shared
