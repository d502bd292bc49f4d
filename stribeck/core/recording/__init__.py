"""Recordings: MCAP traces (write, read, recover, check) and the interchange CSV of RIG.md."""
