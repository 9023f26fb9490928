"""The bottom floor: what plugins, the method and the harness agree on. It imports nothing else of lvspc."""
