# RL-Zoo-style hyperparameters, keyed by environment id.
kmpgym/PushButtonViaSPD-v0: &one_shot
  n_timesteps: 4000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 100000
  learning_starts: 200
  batch_size: 128
  gamma: 0.0             # one decision per episode
  tau: 0.02
  train_freq: 1
  gradient_steps: 8     # cheap next to a 0.25 s episode; the bandit is sample-bound
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
# The uncertain, fragile family: the same one-shot problem.
kmpgym/PushButtonFragileViaSPD-v0:
  <<: *one_shot
# Closed-loop replanning: 11 decisions per episode (every 0.25 s from the approach on).
kmpgym/PushButtonReplanSPD-v0:
  n_timesteps: 250000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.95            # a decision's effect on the press shows within a few decisions
  tau: 0.01
  train_freq: 2
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]
# The tilted, perceived one-shot family: the same one-shot problem.
kmpgym/PushButtonTiltedViaSPD-v0:
  <<: *one_shot
