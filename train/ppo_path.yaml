# The learned selector with the path distance to each marker as a feature (issue 25). Over
# ppo.yaml's defaults: train/ppo_all_robots.yaml's curriculum with the floor-plan families drawn in
# the domain stages (as train/ppo_plans_domain.yaml), and every marker row given `path_distance`
# (its path length over A*'s passable cells, mars_gym/observation.py). ttr and the other rules rank
# markers by the straight line; in a floor plan the marker nearest in a straight line is often
# behind a wall. A new observation, so a new run from its own warm start:
#   python train/train.py --config train/ppo_path.yaml --run runs/ppo_path --no-progress
# Validation as ppo_plans.yaml's: the eight sets and two of floor plans (72 episodes), every 50,000 steps.
# Its best model (150,000 steps, validation 0.826) is agents/models/ppo_path.zip; docs/ppo.md,
# "The path distance to each marker".
env:
  marker_features: [path_distance]
curriculum:
  - timesteps: 100000
    envs:
      - {families: [office, warehouse]}
      - {families: [bsp, cave]}
      - {}
      - {}
  - timesteps: 200000
    envs:
      - {}
      - {domain: true, families: [office, bsp, warehouse, cave, house, dungeon]}
      - {domain: true, families: [house, dungeon]}
      - {domain: true, sensor: lds01, families: [office, bsp, warehouse, cave, house, dungeon]}
  - timesteps: 600000
    learning_rate: 3.0e-5
    envs:
      - {}
      - {domain: true, families: [office, bsp, warehouse, cave, house, dungeon]}
      - {domain: true, families: [house, dungeon]}
      - {domain: true, sensor: lds01, families: [office, bsp, warehouse, cave, house, dungeon]}
validation:
  freq: 50000
  sets:                     # ppo.yaml's eight, then the floor plans for the map2 robot and the base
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
