"""The live rig in Foxglove and Lichtblick: a Foxglove WebSocket server (foxglove-sdk) beside the
API, with the rig's signals, state, events, parameter changes and 3-D scene as channels, every
live setting as a parameter and the rig's commands as services (:mod:`.bridge`)."""
