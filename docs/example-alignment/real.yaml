preset: cpu
tasks: [mw/pick-place-v3, mw/door-open-v3, mw/drawer-close-v3, mw/push-v3, fk/kettle, fk/microwave, fk/slide-cabinet, fk/light-switch]
net: {translation_hidden: [128], latent_dim: 128, trunk_hidden: [128, 128], head_hidden: [128], critic_hidden: [128, 128]}
sac: {batch_size: 128}
train: {epochs: 3, steps_per_epoch: 1500, warmup_steps: 500, max_episode_steps: 150, eval_episodes: 2, affinity_every: 25, buffer_capacity: 50000, latent_states: 64}
