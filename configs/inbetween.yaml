# Motion correction module (mjxrestore.correction): mismatch detection (`correct:`) and the
# mask-conditioned diffusion in-betweener with its training (`inbetween:`); defaults written out.
# A partial root config (mjxrestore.config); `train-inbetween` reads it with its own root schema
# (mjxrestore.correction.train.InbetweenRunConfig: seed, out_dir, inbetween, correct).
#   python -c "from mjxrestore.correction.train import train_inbetween_main as m; m(['out_dir=runs/ib'])"

correct:
  keypoint_tolerance: 0.2  # flag a frame with a keypoint farther than this (m) from its detection
  oks_threshold: 0.5       # ... or a whole-body OKS (projected clip vs keypoints) below this
  mask_tolerance: 0.15     # ... or a body part on average farther than this (m) outside the mask
  mask_threshold: 0.0      # ... or a share of body-surface points in the mask below this (0: off)
  vis_threshold: 0.3       # keypoint confidence that counts as visible
  surface_n_along: 3       # body-surface points: stations per capsule
  surface_n_around: 6      # ... and points per ring
  align_window: 31         # running-median frames of the slow 2D drift (offset, scale); 0: off
  vote_frames: 3           # flag a frame when most of this many frames around it fail (odd)
  dilate: 0                # flags grown by this many frames each side
  merge_gap: 2             # segments this close (clean frames between) are merged
  min_segment: 1
  blend_frames: 3          # border frames cross-faded from the original into the regenerated motion
  context_frames: 16       # known frames wanted on each side of a segment
  end_mode: generate       # segment at a clip end: generate (extrapolate) | hold (nearest clean frame)
  method: interpolate      # interpolate (slerp) | diffusion (the in-betweener, guarded)
  model_path: ""           # "" = the shipped model (mjxrestore/data/models/inbetween)
  guard: true              # diffusion: keep a regenerated segment only where the video prefers it
  guard_margin: 0.0        # ... by more than this (mean of OKS and mask share)
  guard_max_root_speed: 10.0  # refuse a regenerated segment with a faster root (m/s)
  guard_max_offset: 0.5    # ... or with joints this far (m, mean) from the slerp fill

inbetween:
  fps: 30.0
  window: 96               # frames; a multiple of 2 ** (len(channel_mults) - 1)
  use_joint_pos: false     # also predict canonical joint positions (extra loss term)
  residual: true           # generate the difference to the slerp fill of the known frames
  base_channels: 128
  channel_mults: [1, 2, 2]
  res_blocks: 2
  groups: 8
  time_dim: 128
  use_masks: true
  mask_size: 64            # cropped mask side (pixels)
  mask_margin: 0.15
  patch: 8
  vit_dim: 64
  vit_depth: 2
  vit_heads: 4
  mask_dim: 64
  mask_encoder_weights: "" # optional pretrained ViT (flax msgpack of params['params']['mask_encoder'])
  use_keypoints: true      # COCO-17 keypoint condition (normalised to the person's box, MLP)
  kp_hidden: 128
  kp_dim: 64
  kp_vis_threshold: 0.3    # a detection is visible above this confidence
  kp_noise_px: 3.0         # training: keypoint noise std drawn from [0, this] px (256 px image)
  kp_miss: 0.05            # training: probability that a keypoint is missed
  kp_fill: false           # also the 2D pose of the keyframes' slerp fill beside the detections
  video_channels: false    # also the mask/keypoint features as UNet input channels (not only FiLM)
  num_timesteps: 1000
  schedule: cosine         # cosine | linear
  prediction: x0           # x0 | eps
  cond_dropout: 0.1        # classifier-free dropout of keyframes and video (residual: video only)
  mask_dropout: 0.25       # masks dropped alone (keyframes kept): no-mask input seen in training
  kp_dropout: 0.25         # keypoints dropped alone, independently of the masks
  sampler: ddim            # ddim | ddpm
  ddim_steps: 20
  num_samples: 1           # samples per window, averaged (posterior mean; K x the sampling cost)
  guidance_scale: 1.0
  w_root: 1.0
  w_rot: 1.0
  w_pos: 1.0
  w_target: 1.0
  w_fk: 100.0              # joint-position loss (m^2, forward kinematics of the predicted x0)
  batch_size: 32
  steps: 20000
  max_minutes: 0.0         # wall-clock budget (stop, checkpoint and save the model); 0 = none
  learning_rate: 0.0002
  weight_decay: 0.0001
  warmup_steps: 500
  grad_clip: 1.0
  ema_decay: 0.999
  segment_min: 2
  segment_max: 30
  end_segment_prob: 0.15
  mirror: true
  speeds: [0.8, 1.0, 1.25]   # each clip also at these playback speeds (time-warp augmentation)
  camera_distance: [2.5, 5.0]
  camera_height: [0.6, 2.0]
  camera_fov_deg: [40.0, 70.0]
  clips: ["mjxrestore/data/motions/deepmimic/humanoid3d_*.txt", "mjxrestore/data/motions/cmu/*.bvh"]
  holdout: []              # file stems of clips left out of training (quote '01_01': YAML octal)
  log_every: 100
  checkpoint_every: 2000
  keep_checkpoints: 3
