# The next run of the learned selector (issue 25): every robot and both sensors in training, then an
# adaptive stage weighted towards the validation sets PPO loses. Over ppo.yaml's defaults:
#   python train/train.py --config train/ppo_all_robots.yaml --run runs/ppo_all_robots
# Stage 1 is ppo.yaml's (the warm start runs on it); the robots of stages 2-3 are the validation
# sets' (docs/ppo.md), on maps of training seeds only.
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
      - {preset: map2, style: map2, size: [400, 600], robot: {}}
      - {preset: map1, style: map1, size: [600, 900], robot: {}}
      - {sensor: lds01}
  - timesteps: 200000
    envs:
      - {robot: {m2p: 5}}
      - {size: [450, 800]}
      - {preset: map2, style: map2, size: [300, 450], robot: {max_range: 45, obstacle_dist: 7, m2p: 10, radius: 3}}
      - {preset: map1, style: map1, size: [450, 700], robot: {max_range: 100, obstacle_dist: 11, m2p: 20, radius: 5}}
  - timesteps: 1000000
    envs: validation
