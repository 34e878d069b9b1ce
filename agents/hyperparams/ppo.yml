# RL-Zoo-style hyperparameters, keyed by environment id.
kmpgym/PushButtonViaSPD-v0: &one_shot
  n_timesteps: 6000
  n_envs: 2
  policy: MlpPolicy
  n_steps: 64            # per env: 128 one-step episodes per update
  batch_size: 64
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.0             # one decision per episode: no bootstrapping
  gae_lambda: 0.0
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -0.5
# The uncertain, fragile family: the same one-shot problem.
kmpgym/PushButtonFragileViaSPD-v0:
  <<: *one_shot
# Closed-loop replanning: 11 decisions per episode (every 0.25 s from the approach on).
kmpgym/PushButtonReplanSPD-v0:
  n_timesteps: 200000
  n_envs: 2
  policy: MlpPolicy
  n_steps: 1100          # per env: 100 whole episodes per update
  batch_size: 220
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0
