# SAL across three robot domains: Meta-World, the Franka Kitchen and the Fetch arm (the
# salctl-fetch plugin), on the aligned push triple of the plugin's manual-fetch alignment
# (mw/push-v3 ~ fk/light-switch ~ fetch/push), against each domain's single-domain learner on its
# task alone, at equal samples per task: every run steps each of its tasks 30k times (10 epochs of
# 3,000 env steps) and each gradient step takes 128 samples of every task it trains. Every domain
# runs its own episodes (max_episode_steps 0): Meta-World and the kitchen 500 steps, Fetch 50.
# Run it from the repository root, with the plugin installed (README.md in this folder).
config:
  preset: cpu
  sac:
    batch_size: 128
  train:
    epochs: 10
    steps_per_epoch: 3000
    eval_episodes: 5
    max_episode_steps: 0
    buffer_capacity: 100000
    latent_states: 64
seed: [0, 1, 2]
grids:
- arch: sal
  alignment: plugins/salctl-fetch/alignments/manual-fetch.yaml
  ratio: 50-50
  tasks: mw/push-v3,fk/light-switch,fetch/push
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: [mw/push-v3, fk/light-switch, fetch/push]
