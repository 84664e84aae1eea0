"""Experiments that compose the stages: a search's files, the demo, the validation sweep."""
