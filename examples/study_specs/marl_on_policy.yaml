# The `marl` study's on-policy half (issue 24): MAPPO and IPPO (BenchMARL) beside comparison's
# PPO arms, quick budget, paper wind, 5 seeds; the arms are the `marl` preset's, so `--reuse` of
# this study (or of its archive) copies them into a `marl` study, which then trains only the
# off-policy arms (MADDPG, MASAC, TD3). It asks whether a centralized critic (MAPPO) beats
# parameter sharing without one (IPPO, shared PPO) and costs about an hour on 2 cores:
#   uav-marl study run examples/study_specs/marl_on_policy.yaml --out ~/studies/marl_on_policy \
#       --max-concurrent 2
#   uav-marl study archive ~/studies/marl_on_policy results/marl_on_policy
name: marl_on_policy
train_preset: quick
seeds: [0, 1, 2, 3, 4]
overrides: {}
arms:
  mappo:
    run: {framework: benchmarl, algo: mappo, mode: shared}
  ippo:
    run: {framework: benchmarl, algo: ippo, mode: shared}
  ppo_centralized:
    run: {algo: ppo, mode: centralized}
  ppo_shared:
    run: {algo: ppo, mode: shared}
    ppo: {batch_size: 1536}
compare: [[mappo, ippo], [mappo, ppo_shared], [ippo, ppo_shared]]
