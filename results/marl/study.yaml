name: marl
train_preset: quick
seeds:
- 0
- 1
- 2
- 3
- 4
overrides: {}
arms:
  td3_centralized:
    run:
      algo: td3
      mode: centralized
  td3_shared:
    run:
      algo: td3
      mode: shared
    td3:
      update_to_data: 0.08333333333333333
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
  maddpg:
    run:
      framework: benchmarl
      algo: maddpg
      mode: shared
  masac:
    run:
      framework: benchmarl
      algo: masac
      mode: shared
compare:
- - mappo
  - ippo
- - mappo
  - ppo_shared
- - ippo
  - ppo_shared
- - maddpg
  - td3_shared
- - mappo
  - td3_centralized
- - maddpg
  - td3_centralized
- - masac
  - td3_centralized
- - maddpg
  - masac
