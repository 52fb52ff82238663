# The next run of the learned selector (issue 25): every robot and both sensors in training, then an
# adaptive stage weighted towards the validation sets PPO loses. Over ppo.yaml's defaults:
#   python train/train.py --config train/ppo_all_robots.yaml --run runs/ppo_all_robots
# Stage 1 is ppo.yaml's (the warm start runs on it). Stage 2 draws a robot and a map at every
# episode (domain randomisation: mars_gym/training/domain_randomisation.py, from the map3 robot to
# the map1 robot and between), one entry of it with the LDS-01, beside the base robot. Stage 3
# runs the validation sets' robots, drawn towards those PPO loses. Training maps only.
curriculum:
  - timesteps: 100000
    envs:
      - {families: [office, warehouse]}
      - {families: [bsp, cave]}
      - {}
      - {}
  - timesteps: 300000
    envs:
      - {}
      - {domain: true}
      - {domain: true}
      - {domain: true, sensor: lds01}
  - timesteps: 1000000
    envs: validation
