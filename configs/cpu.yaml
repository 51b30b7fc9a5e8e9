# CPU-sized settings for the main job on a laptop or CI machine (2 cores): few envs, few
# iterations. Adaptation stops far earlier than on a GPU, so clips may not reach `success` here;
# the summary says so (frames after a tracking failure are the input's, see AdaptResult).
# Body-floor contacts so that a humanoid that loses balance lands on the floor instead of sinking
# through it (a policy export brings its own humanoid settings: adapt.humanoid_from_policy).
humanoid:
  contact_mode: floor
adapt:
  # the controller's self-collision (contact_mode full) costs the CPU 5-9x in compile and steps
  contact_mode: floor
  num_envs: 16
  max_iters: 20
  eval_every: 5
  unroll_length: 8
  num_minibatches: 2
  num_epochs: 2
ppo:
  policy_sizes: [256, 256]
  value_sizes: [256, 256]
