# Issue #35 section 2: our pre-training recipe against PHC's choices, one knob group at a time, as
# one vmapped program (every key here is a traced hyperparameter: rl.sweep.sweepable_keys).
#   mjxrestore pretrain --file experiments/sweeps/recipe_vs_phc.yaml train.run_dir=runs/phc
#   mjxrestore sweep --file experiments/sweeps/recipe_vs_phc.yaml      # list and validate
# Pick by clips tracked per env step (sweep.json's eval scores); keep every point's metrics.jsonl.
overrides:
  - train.vmap_sweep=true
  - env.num_envs=2048            # per member: 5 members x 2048 = 10240 envs on one GPU
  - humanoid.contact_mode=floor
  - ppo.policy_sizes=[1024,512,256]
  - ppo.value_sizes=[1024,512,256]
  - train.mirror=true
points:
  - []                           # ours: errors summed over x, y, z (3x sharper than PHC's at one k)
  - [env.reward.k_pos=33.333, env.reward.k_linvel=0.03333, env.reward.k_angvel=0.03333]  # PHC's mean
  - [amp.reward_weight=2.0]      # style:task 2:1 as PHC weights AMP (ours 1:2)
  - [env.reward.energy_coef=5e-6]  # a quarter of the energy penalty (-0.117 a step against 0.04 style)
  - [ppo.max_grad_norm=10.0]     # clip at the pre-clip norms seen (10-12), not 1.0
