"""Search: the evaluation yardstick, the latent-program env, PPO, CEM."""
