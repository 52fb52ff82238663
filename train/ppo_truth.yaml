# The learned selector over every robot with a privileged critic (issue 25, item 3). Over ppo.yaml's
# defaults, train/ppo_all_robots.yaml's curriculum with the critic also reading the truth's
# unexplored free space (env.critic_truth: observation.CriticTruth; the actor never reads it):
#   python train/train.py --config train/ppo_truth.yaml --run runs/ppo_truth
# Stage 3 runs 1,000,000 steps at 3e-5, for the two hours of training that the issue asks for;
# the best model is selected on validation, so the length only bounds the search.
env:
  critic_truth: true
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
  - timesteps: 1000000
    learning_rate: 3.0e-5
    envs:
      - {}
      - {domain: true}
      - {domain: true}
      - {domain: true, sensor: lds01}
