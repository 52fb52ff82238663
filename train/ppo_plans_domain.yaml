# The learned selector with the floor-plan families from the start of the domain stage (issue 25).
# Over ppo.yaml's defaults: train/ppo_all_robots.yaml's first stage (its run to 100,352 steps), then
# the domain stage at 1e-4 with the house and dungeon families drawn beside the four (where the
# earlier runs gained; ppo_plans.yaml, which adds them at 3e-5 after the peak, drifted), then a
# third of the learning rate. Validation as ppo_plans.yaml's: the eight sets and two of floor plans.
# Its run (docs/ppo.md): best 0.869 at 300,352 steps, against the default's 0.856 on the same 72
# episodes, so the default stays.
#   mkdir -p runs/ppo_plans_domain/checkpoints
#   cp runs/ppo_all_robots_t/warm_start.* runs/ppo_plans_domain/
#   cp runs/ppo_all_robots_t/checkpoints/ppo_100352_steps.zip runs/ppo_plans_domain/checkpoints/
#   python train/train.py --config train/ppo_plans_domain.yaml --run runs/ppo_plans_domain --resume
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
