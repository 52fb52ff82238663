# MaskablePPO marker selector (MarkerSetPolicy): hyperparameters, curriculum and validation.
# Maps are generated (mars_gym.mapgen); map1-3 and the external test maps are never trained on.
env:                        # the base of every worker's env; a curriculum entry changes some keys
  families: [office, bsp, warehouse, cave]
  size: [200, 300]          # height, width (px)
  style: map3               # feature sizes of the map3 preset
  train_seeds: [0, 100000]  # map seeds drawn for training
  preset: map3
  robot: {m2p: 20}          # 4x the map3 speed (0.4 px and 0.2 rad per pose): 4x fewer poses per decision
  max_markers: 32
  observation: v2           # in the robot's units (design §14)
  marker_features: []
  completion_check: true    # design §13: train with the shadow-effect check on
  reward_scale: 16.0        # T per unit of reward: 1,000 poses of the base robot (T = 62.5 poses)
  reward_unit: range_time   # every robot's reward in its own T, as v2's observation (docs/ppo.md; was pose)
  critic_truth: false       # the critic also reads the truth's unexplored space (CriticTruth; training only)
  shaping: true             # potential-based shaping on the unknown observable space, gamma = ppo.gamma
  sensor: ideal             # the LiDAR (mars_gym.sensor presets; docs/realism.md); train.py --sensor
  pose: exact               # exact | odometry | matched (mars_gym.odometry); train.py --pose
  movers: static            # static | office | crowd (mars_gym.movers; docs/movers.md); train.py --movers
# Stages in order, each with its env steps and its env entries (the same number in every stage:
# the rollout buffer is n_steps x entries x workers_per_entry); an entry gives the env keys it changes.
curriculum:
  - timesteps: 100000
    envs:
      - {families: [office, warehouse]}
      - {families: [bsp, cave]}
      - {}
      - {}
  - timesteps: 140000
    envs:
      - {}
      - {size: [300, 450]}
      - {robot: {m2p: 10}}
      - {size: [450, 800]}
  - timesteps: 180000
    envs:
      - {}
      - {size: [450, 800]}
      - {preset: map2, style: map2, size: [400, 600], robot: {}}
      - {preset: map1, style: map1, size: [600, 900], robot: {}}
  - timesteps: 200000        # added when the first three had run (train.py --resume takes appended stages)
    envs:
      - {}
      - {size: [450, 800]}
      - {robot: {m2p: 5}}
      - {preset: map2, style: map2, size: [400, 600], robot: {}}
warm_start:                 # behaviour cloning of a scripted rule, DAgger, a value pre-fit, then PPO
  rule: ttr
  episodes: 8               # expert episodes (stage 1's envs, in turn)
  dagger_rounds: 2          # rounds of the policy driving, the rule relabelling
  dagger_episodes: 4
  epochs: 8                 # cross-entropy epochs after each round
  value_episodes: 6         # Monte Carlo returns of the cloned policy
  value_epochs: 30
validation:                 # model selection: paired episodes against the rule, no test uses them
  map_seeds: [900000, 900002]   # per family and set: 2 maps
  start_seeds: 1                # x 4 families x 8 sets = 64 episodes
  sets:                     # every robot of training and between them, both sensors: env keys over the base env
    - {}                                                        # map3 robot at m2p 20, 200 x 300 (the base)
    - {robot: {m2p: 5}}                                         # the map3 robot at its own speed
    - {preset: map2, style: map2, size: [400, 600], robot: {}}  # the map2 robot
    - {preset: map1, style: map1, size: [600, 900], robot: {}}  # the map1 robot
    - {preset: map2, style: map2, size: [300, 450], robot: {max_range: 45, obstacle_dist: 7, m2p: 10, radius: 3}}
    - {preset: map1, style: map1, size: [450, 700], robot: {max_range: 100, obstacle_dist: 11, m2p: 20, radius: 5}}
    - {sensor: lds01}                                           # the realistic sensor (TurtleBot3's LiDAR)
    - {preset: map2, style: map2, size: [400, 600], robot: {}, sensor: lds01}
  freq: 100000              # env steps between validations (and one after the warm start)
  pose_limit: 4             # an episode is cut at this many times the rule's poses (counted as truncated)
policy:
  embed_dim: 64
  n_heads: 4
  n_layers: 1               # the shipped model: 2 (docs/ppo.md, the A/B of one attention layer)
  critic_dim: 128
checkpoint_freq: 20000
seed: 0
workers_per_entry: 2        # each curriculum entry runs in this many workers: 8 envs, one batched forward pass
rollouts: workers           # workers: each process collects its envs' rollout on its own (rollouts.py); lockstep: SB3's
env_processes: auto         # the processes the envs step in (BatchedSubprocVecEnv): auto, one per core, or a number; speed only
torch_threads: {collect: 1, update: 2}   # the learner's torch threads: 1 while the workers step, 2 in PPO's update
ppo:
  n_steps: 128              # per worker: 8 workers, 1,024 a rollout (the shipped model: 256 x 4 workers)
  batch_size: 256
  n_epochs: 2               # the shipped model: 4 (docs/ppo.md, the A/B of the speed settings)
  learning_rate: 0.0001
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
