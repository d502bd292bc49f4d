"""The viser COCKPIT panel: one module per part, composed by :mod:`stribeck.web.panel`."""
