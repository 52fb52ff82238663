# The learned selector with the floor-plan families (issue 25). Over ppo.yaml's defaults:
# train/ppo_all_robots.yaml's first two stages (the default model's run to 200,352 steps), then
# stage 3 at 3e-5 with the house and dungeon families (mars_gym.mapgen.PLAN_FAMILIES) drawn beside
# the four, and validation on them too: the default model needs 1.01x ttr's poses on generated
# houses and 2.1x frontier's on generated dungeons (docs/ppo.md), as on the external HouseExpo
# plans and DungeonMaps, which no training or validation reads.
#   mkdir -p runs/ppo_plans/checkpoints
#   cp runs/ppo_all_robots/warm_start.* runs/ppo_plans/
#   cp runs/ppo_all_robots/checkpoints/ppo_200352_steps.zip runs/ppo_plans/checkpoints/
#   python train/train.py --config train/ppo_plans.yaml --run runs/ppo_plans --resume
curriculum:
  - timesteps: 100000
    envs:
      - {families: [office, warehouse]}
      - {families: [bsp, cave]}
      - {}
      - {}
  - timesteps: 100000
    envs:
      - {}
      - {domain: true}
      - {domain: true}
      - {domain: true, sensor: lds01}
  - timesteps: 700000
    learning_rate: 3.0e-5
    envs:
      - {}
      - {domain: true, families: [office, bsp, warehouse, cave, house, dungeon]}
      - {domain: true, families: [house, dungeon]}
      - {domain: true, sensor: lds01, families: [office, bsp, warehouse, cave, house, dungeon]}
validation:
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
