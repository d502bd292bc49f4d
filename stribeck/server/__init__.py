"""The real-time server: the loop thread, its command models and hub, TRACE captures,
diagnosis jobs, the REST and websocket API."""
