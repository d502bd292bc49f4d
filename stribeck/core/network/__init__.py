"""The dedicated friction network and its training."""
