preset: cpu
train: {epochs: 8, steps_per_epoch: 2000, eval_episodes: 10}
