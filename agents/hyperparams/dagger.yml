# DAgger (Ross, Gordon and Bagnell, AISTATS 2011) from the sensed-spring controller told the
# true spring and axis (agents.distill.DAgger), keyed by environment id. n_timesteps is the
# budget of labelled decisions: whole rounds of episodes_per_round episodes (11 decisions
# each) fit in it, 100000 → 15 rounds (99 000 decisions). Each round refits the student
# (an MLP, 256-256) for `epochs` passes over everything labelled so far.
kmpgym/PushButtonTiltedReplanSPD-v5:
  n_timesteps: 100000
  episodes_per_round: 600
  history: 5             # the last 5 observations (README, tilted v5: 3 → 5 gained ~2 points)
  epochs: 40
  batch_size: 256
  learning_rate: 0.001
