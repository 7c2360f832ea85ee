# The synthetic schedule with the matching loss on RB-NetC's correlation in rounds 1-3 (weight 1), for
# benchmarks/bench_train_seeds.py --experiment matching --schedule benchmarks/schedules/synthetic-matching.yaml
name: synthetic-matching
optimizer:
  betas: [0.9, 0.999]
  amsgrad: true
  weight_decay: 0.0
  ema: 0.99
  ema_warmup: true
rounds:
- weights: [0.32, 0.16, 0.08, 0.04, 0.02, 0.01, 0.005]
  steps: 200
  lr: 0.002
  lr_decay: 0.5
  lr_decay_every: 100
  warmup: 0
  matching: 1.0
- weights: [0.6, 0.32, 0.08, 0.04, 0.02, 0.01, 0.005]
  steps: 200
  lr: 0.002
  lr_decay: 0.5
  lr_decay_every: 100
  warmup: 0
  matching: 1.0
- weights: [0.8, 0.16, 0.04, 0.02, 0.01, 0.005, 0.0025]
  steps: 200
  lr: 0.002
  lr_decay: 0.5
  lr_decay_every: 100
  warmup: 0
  matching: 1.0
- weights: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  steps: 900
  lr: 0.002
  lr_decay: 0.5
  lr_decay_every: 300
  warmup: 0
  matching: 0.0
