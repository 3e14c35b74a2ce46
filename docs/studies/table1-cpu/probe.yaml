# Single-task probes before the table1 study at cpu scale: which tasks does the single-domain
# learner bring to 90% success within the cpu budget? The cpu scale's configuration
# (salctl/studies.py), with 128 samples per task per gradient step as the study gives each task.
config:
  preset: cpu
  sac: {batch_size: 128}
  train: {epochs: 8, steps_per_epoch: 5000, eval_episodes: 10, max_episode_steps: 500,
          buffer_capacity: 100000, latent_states: 64}
arch: single
alignment: unique
seed: 0
tasks: [mw/drawer-close-v3, fk/slide-cabinet, mw/door-open-v3, fk/microwave,
        mw/window-close-v3, fk/light-switch, mw/reach-v3, fk/bottom-right-burner]
