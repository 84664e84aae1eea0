"""Visualisation: videos, Rerun logs and plots replayed from stored trajectories."""
