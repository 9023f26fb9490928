"""The lvspc hooks of lvspc-rigid-link."""
