# One trial of the `marl` study, MASAC seed 2, run as a study of its own so that it could go
# before MADDPG seed 2 (Tune keeps a started study's order): a long-study TD3 trial on the other
# core trained 0.90 episodes per CPU-second beside MASAC and 0.76 beside MADDPG (BENCHMARKS, "The
# long study"). The arm is the `marl` preset's, so `--reuse` copies the finished trial into a
# `marl` study:
#   uav-marl study run examples/study_specs/marl_masac_seed_2.yaml --out ~/studies/marl_masac_seed_2 \
#       --max-concurrent 1
#   uav-marl study run marl --out ~/studies/marl --reuse results/marl ~/studies/marl_masac_seed_2
name: marl_masac_seed_2
train_preset: quick
seeds: [2]
overrides: {}
arms:
  masac:
    run: {framework: benchmarl, algo: masac, mode: shared}
compare: []
