"""Training of the learned marker selector (MaskablePPO, sb3-contrib): ``train.main`` is
``train/train.py`` and the ``mars-gym-train`` console script; ``ppo.yaml`` holds the shipped
hyperparameters and training env. Needs the ``rl`` extra."""
