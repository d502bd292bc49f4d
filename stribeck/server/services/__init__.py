"""Services that the API and the panel/CLI both call."""
