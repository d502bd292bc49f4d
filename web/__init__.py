"""The viser COCKPIT panel: filled by the panel issue."""
