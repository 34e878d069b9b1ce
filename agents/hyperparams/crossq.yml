# RL-Zoo-style hyperparameters, keyed by environment id: CrossQ (Bhatt et al., ICLR 2024;
# SBX's implementation): batch-normalised critics without target networks, one gradient
# step per decision, 3-step returns.
# Closed-loop replanning: 11 decisions per episode (every 0.25 s from the approach on).
kmpgym/PushButtonReplanSPD-v0:
  n_timesteps: 50000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128        # with the 128-wide critics: a short update on one core
  gamma: 0.95            # a decision's effect on the press shows within a few decisions
  train_freq: 2          # calls of the 2 envs: 4 decisions
  gradient_steps: 4      # one update per decision, 4 per compiled call (less overhead)
  n_steps: 3             # 3-step returns: fewer decisions to learn (README, closed loop)
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# The tilted, perceived family (kmpgym.envs.TILTED_KWARGS): the same closed-loop problem with
# the perceived axis and the force vector observed; per-axis gains via the env argument
# stiffness_structure="diagonal".
kmpgym/PushButtonTiltedReplanSPD-v0:
  n_timesteps: 30000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# Its one-shot sibling: one decision per episode, the same learner and budget in decisions.
kmpgym/PushButtonTiltedViaSPD-v0:
  n_timesteps: 30000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.0             # one decision per episode
  train_freq: 2
  gradient_steps: 4
  n_steps: 1
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# v1 of the tilted family: the stiffness prior and the via-points in the perceived button frame;
# the noisy-axis family (axis perceived at 10 deg) takes the same learner.
kmpgym/PushButtonNoisyAxisReplanSPD-v1: &replan_v1
  n_timesteps: 100000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
kmpgym/PushButtonTiltedReplanSPD-v1:
  n_timesteps: 100000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
kmpgym/PushButtonTiltedReplanSPD-v2:
  n_timesteps: 100000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# v3: v2's learner and budget; the action a residual about the sensed-spring controller.
kmpgym/PushButtonTiltedReplanSPD-v3:
  n_timesteps: 100000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# v4: v3's learner and budget; the controller bounded by the family.
kmpgym/PushButtonTiltedReplanSPD-v4:
  n_timesteps: 100000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# v5: v4 with the controller's state observed; CrossQ as the RL peer of its DAgger default.
kmpgym/PushButtonTiltedReplanSPD-v5:
  n_timesteps: 100000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.95
  train_freq: 2
  gradient_steps: 4
  n_steps: 3
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
kmpgym/PushButtonNoisyAxisViaSPD-v1: &oneshot_v1
  n_timesteps: 30000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.0
  train_freq: 2
  gradient_steps: 4
  n_steps: 1
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
kmpgym/PushButtonTiltedViaSPD-v1:
  n_timesteps: 30000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.0
  train_freq: 2
  gradient_steps: 4
  n_steps: 1
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [128, 128]
      qf: [128, 128]
# The paper's one-shot task (its default learner is SBX SAC, sbx_sac.yml): CrossQ with SBX
# SAC's budget, start and network, one update per decision (#25 item 4's comparison).
kmpgym/PushButtonViaSPD-v0:
  n_timesteps: 4000
  n_envs: 2
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 100000
  learning_starts: 200
  batch_size: 128
  gamma: 0.0             # one decision per episode
  train_freq: 1          # calls of the 2 envs: 2 decisions
  gradient_steps: 2
  n_steps: 1
  policy_delay: 3
  ent_coef: auto
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [128, 128]
