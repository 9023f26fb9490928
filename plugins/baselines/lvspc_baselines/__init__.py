"""lvspc's RL baselines, CURL and PlaNet, trained directly on a complex env (``lvspc baseline``)."""

__version__ = "0.1.0"
