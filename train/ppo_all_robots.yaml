# The learned selector over every robot (issue 25). Over ppo.yaml's defaults:
#   python train/train.py --config train/ppo_all_robots.yaml --run runs/ppo_all_robots
# Stage 1 is ppo.yaml's (the warm start runs on it). Stage 2 draws a robot and a map at every
# episode (domain randomisation: mars_gym/training/domain_randomisation.py, from the map3 robot to
# the map1 robot and between), one entry of it with the LDS-01, beside the base robot. Stage 3
# goes on with the same workers at a third of the learning rate. Training maps only.
# Two runs before it (docs/ppo.md) had 300,000 steps of stage 2 and then an adaptive stage over
# the validation sets' robots: both peaked inside stage 2 (at 200,000 and 300,000 steps) and got
# worse from there on every set, so stage 2 ends at the first peak and the adaptive stage is gone.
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
      - {domain: true}
      - {domain: true}
      - {domain: true, sensor: lds01}
