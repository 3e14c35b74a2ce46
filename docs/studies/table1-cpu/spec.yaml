# salctl study table1 (Tables 1, 4 and 5, sections 4.4-4.5) at scale cpu, 3 seed(s).
# Run it with `salctl sweep FILE` or `salctl study run table1 --scale cpu`.
config:
  preset: cpu
  sac:
    batch_size: 256
  train:
    epochs: 8
    steps_per_epoch: 5000
    eval_episodes: 10
    max_episode_steps: 500
    buffer_capacity: 100000
    latent_states: 64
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
  tasks: fk/microwave,fk/slide-cabinet
- arch: sal
  alignment: manual
  ratio: 50-50
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/microwave,fk/slide-cabinet
- arch: sal
  alignment: manual
  ratio: high-fk
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/microwave,fk/slide-cabinet
- arch: sal
  alignment: manual
  ratio: high-mw
  tasks: mw/drawer-close-v3,mw/reach-v3,fk/microwave,fk/slide-cabinet
