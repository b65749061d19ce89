"""Training with stable-baselines3 (`uav_marl.train`)."""
