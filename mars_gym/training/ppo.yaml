# MaskablePPO marker selector: hyperparameters and the training environment.
# Maps are generated (mars_gym.mapgen); map1-3 and the external test maps are never trained on.
env:
  families: [office, bsp, warehouse, cave]
  size: [200, 300]          # height, width (px)
  style: map3               # feature sizes of the map3 preset
  train_seeds: [0, 100000]  # map seeds drawn for training
  eval_seeds: [900000, 900006]  # held-out maps for the EvalCallback (and eval of the trained model)
  preset: map3
  robot: {m2p: 20}          # 4x the map3 speed (0.4 px and 0.2 rad per pose): 4x fewer poses per decision
  max_markers: 16
  observation: v1           # the shipped model's; v2 (the robot's units) waits for the learned-selector issue
  marker_features: []       # the ablation (docs/ppo.md): unknown_around made the selector worse
  completion_check: true    # SPEC §13: train with the shadow-effect check on
  reward_scale: 1000.0
behaviour_cloning:          # warm start: imitate a scripted rule on training maps, then PPO
  rule: proximity
  episodes: 8
  epochs: 8
total_timesteps: 100000
n_envs: 2
eval_freq: 20000            # env steps (all envs together) between evaluations
n_eval_episodes: 6
checkpoint_freq: 20000
seed: 0
ppo:
  n_steps: 512
  batch_size: 256
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: {pi: [128, 128], vf: [128, 128]}
