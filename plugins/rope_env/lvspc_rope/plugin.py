"""The lvspc hooks of lvspc-rope."""
