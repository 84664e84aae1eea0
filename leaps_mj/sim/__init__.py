"""Simulation: the MuJoCo arena, unicycle primitives, the Gymnasium env, rollouts."""
