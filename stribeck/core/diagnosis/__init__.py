"""Sim-to-real gap diagnosis: what measured and simulated runs say about the friction drive."""
