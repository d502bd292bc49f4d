"""stribeck's core: the rig, its controllers, the network, the experiments, the diagnosis and
the recordings; no web code, and no server."""
