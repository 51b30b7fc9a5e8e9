# AMP discriminator (mjxrestore.rl.config.AMPConfig); defaults written out. A partial root config
# (mjxrestore.config): everything sits under `amp:`.

amp:
  enabled: true
  # Static.
  num_frames: 2            # K consecutive AMP feature vectors per sample (2: a transition)
  disc_sizes: [1024, 512]
  activation: relu         # relu | silu | elu | tanh
  loss: lsgan              # lsgan (targets +1 / -1, reward max(0, 1 - (D-1)^2/4)) | bce
  normalize_obs: true
  num_epochs: 1
  num_minibatches: 4
  batch_size: 4096         # reference (positive) samples per minibatch
  replay_size: 200000      # policy samples kept
  replay_mode: fifo        # fifo | reservoir
  replay_fraction: 0.5     # share of each minibatch's negatives drawn from the replay buffer

  # Numeric: traced hyperparameters and the optimiser's.
  learning_rate: 0.0001
  max_grad_norm: 1.0       # 0: no clipping
  w_gp: 5.0                # gradient penalty on reference samples
  w_logit: 0.01            # L2 on the logit layer's weights
  w_decay: 0.0001          # L2 on every kernel
  reward_weight: 0.5       # weight of the style reward in the total reward
  obs_clip: 5.0
