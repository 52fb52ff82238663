# The path-distance selector trained on under the real sensor and the scan matcher's pose (issue 25).
# train/ppo_path.yaml's run to its checkpoint at 140,352 steps (its validation peak was at 150,000),
# then a stage at 3e-5 in which half the workers drive the Hokuyo UTM-30LX with the scan matcher and
# a gyro's heading (`sensor: utm30lx, pose: matched_gyro`, the realistic preset of the test sets), on
# every family and on the floor plans. ppo_path.zip was trained under the exact pose only, and under
# the real sensor it needs 5 % more poses than the default on the generated maps (docs/ppo.md).
# Validation: ppo_path.yaml's 72 episodes and 12 more under the real preset.
#   mkdir -p runs/ppo_path_real/checkpoints
#   cp runs/ppo_path/warm_start.* runs/ppo_path_real/
#   cp runs/ppo_path/checkpoints/ppo_140352_steps.zip runs/ppo_path_real/checkpoints/
#   python train/train.py --config train/ppo_path_real.yaml --run runs/ppo_path_real --resume --no-progress
env:
  marker_features: [path_distance]
curriculum:
  - timesteps: 100000
    envs:
      - {families: [office, warehouse]}
      - {families: [bsp, cave]}
      - {}
      - {}
  - timesteps: 40000           # ppo_path.yaml's second stage, cut where this run takes over
    envs:
      - {}
      - {domain: true, families: [office, bsp, warehouse, cave, house, dungeon]}
      - {domain: true, families: [house, dungeon]}
      - {domain: true, sensor: lds01, families: [office, bsp, warehouse, cave, house, dungeon]}
  - timesteps: 460000
    learning_rate: 3.0e-5
    envs:
      - {}
      - {domain: true, families: [office, bsp, warehouse, cave, house, dungeon]}
      - {domain: true, sensor: utm30lx, pose: matched_gyro, families: [office, bsp, warehouse, cave, house, dungeon]}
      - {domain: true, sensor: utm30lx, pose: matched_gyro, families: [house, dungeon]}
validation:
  freq: 50000
  sets:                     # ppo_path.yaml's ten, then the base robot and the floor plans under the real preset
    - {}
    - {robot: {m2p: 5}}
    - {preset: map2, style: map2, size: [400, 600], robot: {}}
    - {preset: map1, style: map1, size: [600, 900], robot: {}}
    - {preset: map2, style: map2, size: [300, 450], robot: {max_range: 45, obstacle_dist: 7, m2p: 10, radius: 3}}
    - {preset: map1, style: map1, size: [450, 700], robot: {max_range: 100, obstacle_dist: 11, m2p: 20, radius: 5}}
    - {sensor: lds01}
    - {preset: map2, style: map2, size: [400, 600], robot: {}, sensor: lds01}
    - {families: [house, dungeon], preset: map2, style: map2, size: [400, 600], robot: {}}
    - {families: [house, dungeon]}
    - {sensor: utm30lx, pose: matched_gyro}
    - {families: [house, dungeon], preset: map2, style: map2, size: [400, 600], robot: {}, sensor: utm30lx, pose: matched_gyro}
