config: demo-config.yaml
ratio: [50-50, high-fk]
seed: [0, 1]
