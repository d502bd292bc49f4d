"""The instruments: benchmarks, the soak, the panel benchmark, the sweep benchmark, and the
server run as a subprocess for them. Product code never imports this package."""
