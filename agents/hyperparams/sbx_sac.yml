# RL-Zoo-style hyperparameters, keyed by environment id: SAC in SBX (JAX).
# The paper's one-shot task (its default learner): the torch SAC's settings
# (agents/hyperparams/sac.yml), in JAX; 2400 decisions lost held-out success (README).
kmpgym/PushButtonViaSPD-v0:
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
  gradient_steps: 8
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
# Closed-loop replanning (CrossQ's rival in the closed-loop study): the torch SAC's settings
# with one gradient step per decision and 3-step returns; 11 decisions per episode.
kmpgym/PushButtonReplanSPD-v0:
  n_timesteps: 50000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.95
  tau: 0.01
  train_freq: 2          # calls of the 2 envs: 4 decisions
  gradient_steps: 4      # one update per decision, as CrossQ
  n_steps: 3             # 3-step returns, as CrossQ
  ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]
# The tilted, perceived family: the same closed-loop settings.
kmpgym/PushButtonTiltedReplanSPD-v0:
  n_timesteps: 30000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.95
  tau: 0.01
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]
