"""Experiments as functions that return data: identify, train, track, Table 1."""
