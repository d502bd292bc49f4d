"""stribeck: an open COCKPIT/TRACE experiment panel around a simulated robot drive with friction.

``core`` holds the physics and everything offline, ``server`` the real-time loop and its API,
``web`` the panel; ``cli`` is the composition root, the one module that wires them together.
"""
