"""The continual-learning study in simulation (`fan_ros study`): task streams x normalization protocols x seeds,
experience-replay fine-tuning, the score matrices c[i][j] and AS/BWT/FWT. Imports sim_bridge (pybullet)."""
