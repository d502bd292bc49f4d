"""TRACE captures: the engine on the loop thread, the writer process, recovery of cut-short files."""
