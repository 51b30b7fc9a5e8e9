# PPO (mjxrestore.rl.config.PPOConfig); defaults written out. A partial root config
# (mjxrestore.config): everything sits under `ppo:`. The env count is env.num_envs.

ppo:
  # Static: these shape the compiled iteration (a change recompiles).
  unroll_length: 32        # control steps per env per iteration
  num_minibatches: 4       # per epoch; num_envs x unroll_length must divide evenly
  num_epochs: 5
  normalize_adv: true      # standardise advantages per minibatch
  normalize_obs: true      # running mean/var observation normaliser
  policy_sizes: [1024, 1024, 512]
  value_sizes: [1024, 1024, 512]
  activation: silu         # relu | silu | elu | tanh
  log_std_init: -2.9       # exploration std exp(-2.9) ~ 0.055 (PHC)
  learn_log_std: false     # false: the std stays fixed (no gradient)
  lr_schedule: fixed       # fixed | kl_adaptive (/lr_factor when kl > 2 kl_target, x when < kl_target/2)

  # Numeric: traced hyperparameters and the optimiser's.
  learning_rate: 2.0e-05
  lr_min: 1.0e-06
  lr_max: 0.01
  lr_factor: 1.5
  max_grad_norm: 1.0       # 0: no clipping
  gamma: 0.99
  gae_lambda: 0.95
  clip_eps: 0.2
  value_clip: 0.2          # 0: unclipped value loss
  value_coef: 0.5
  entropy_coef: 0.0
  bounds_coef: 10.0        # penalty on action means outside [-action_bound, action_bound]
  action_bound: 1.0
  kl_target: 0.01
  kl_stop: 0.0             # > 0: a minibatch step taking the policy past this approx KL is undone
  obs_clip: 5.0            # normalised observations clipped to +-obs_clip
