"""The REST API, one router per resource; :mod:`stribeck.server.app` mounts them. What the routes
share is in :mod:`stribeck.server.api.deps`."""
