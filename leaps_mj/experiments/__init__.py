"""Experiments that compose the stages: a search's outputs on disk, the demo."""
