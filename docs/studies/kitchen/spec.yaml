# salctl study kitchen (ours, not the paper's: its Table 5 single-domain column) at scale cpu, 3 seed(s).
# Run it with `salctl sweep FILE` or `salctl study run kitchen --scale cpu`.
config:
  preset: cpu
  sac:
    batch_size: 128
  train:
    epochs: 30
    steps_per_epoch: 5000
    eval_episodes: 10
    max_episode_steps: 500
    buffer_capacity: 150000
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
  tasks: fk/slide-cabinet
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/light-switch
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/microwave
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/bottom-right-burner
- arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/right-hinge-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '1'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '2'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '2'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/light-switch
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '3'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '3'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/light-switch
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '4'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '4'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/light-switch
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '5'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '6'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
- config:
    preset: cpu
    sac:
      batch_size: 128
      target_entropy_scale: 0.0
    train:
      epochs: 30
      steps_per_epoch: 5000
      eval_episodes: 10
      max_episode_steps: 500
      buffer_capacity: 150000
      latent_states: 64
      stop_after_held: 2
    reward_versions:
      fk: '4'
  arch: single
  alignment: unique
  ratio: 50-50
  tasks: fk/slide-cabinet
