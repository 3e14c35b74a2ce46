# Second round of single-task probes: the kitchen tasks that showed the most return in the first
# round (probe.yaml), with twice the steps (80k per task, 16 epochs of 5,000) and 256 samples of
# the task per gradient step. Same networks and evaluation as the cpu scale (salctl/studies.py).
config:
  preset: cpu
  sac: {batch_size: 256}
  train: {epochs: 16, steps_per_epoch: 5000, eval_episodes: 10, max_episode_steps: 500,
          buffer_capacity: 100000, latent_states: 64}
arch: single
alignment: unique
seed: 0
tasks: [fk/microwave, fk/bottom-right-burner, fk/slide-cabinet, fk/light-switch]
