# CPU-sized settings for the main job on a laptop or CI machine (2 cores): few envs, few
# iterations, foot-floor contacts only. Adaptation stops earlier than on a GPU, so hard clips may
# not reach `success` here; the summary says so.
humanoid:
  contact_mode: feet
adapt:
  num_envs: 16
  max_iters: 20
  eval_every: 5
  unroll_length: 8
  num_minibatches: 2
  num_epochs: 2
ppo:
  policy_sizes: [256, 256]
  value_sizes: [256, 256]
