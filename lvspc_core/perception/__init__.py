"""Perception: offline data collection with domain randomization, the probabilistic CNN ensemble, training.

``data`` writes and streams datasets, ``ensemble`` holds the networks and checkpoints, ``training`` fits them.
"""
