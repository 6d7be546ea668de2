"""Bag replay into the graph and controller-in-the-loop regression."""
