"""The panel's tabs, one module each, composed by :mod:`stribeck.web.panel`."""
