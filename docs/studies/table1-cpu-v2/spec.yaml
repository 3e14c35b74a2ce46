# salctl study table1-v2 (Tables 1, 4 and 5 again, in the paper's early regime (ours)) at scale cpu, 3 seed(s).
# Run it with `salctl sweep FILE` or `salctl study run table1-v2 --scale cpu`.
config:
  preset: cpu
  sac:
    batch_size: 256
  train:
    epochs: 12
    steps_per_epoch: 10000
    eval_episodes: 10
    max_episode_steps: 500
    buffer_capacity: 120000
    latent_states: 64
    stop_after_held: 2
seed:
- 0
- 1
- 2
grids:
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: mw/drawer-close-v3,mw/reach-v3
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet,fk/light-switch
- arch: sal
  alignment: manual
  ratio: 50-50
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/slide-cabinet,fk/light-switch
- arch: sal
  alignment: manual
  ratio: high-fk
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/slide-cabinet,fk/light-switch
- arch: sal
  alignment: manual
  ratio: high-mw
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/slide-cabinet,fk/light-switch
- config:
    preset: cpu
    sac:
      batch_size: 256
      actor_update: joint
    train:
      epochs: 12
      steps_per_epoch: 10000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 120000
      latent_states: 64
      stop_after_held: 2
  arch: sal
  alignment: manual
  ratio: 50-50
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/slide-cabinet,fk/light-switch
