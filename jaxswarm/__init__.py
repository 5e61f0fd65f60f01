"""jaxswarm: JAX-vectorised Deep Q-learning for UAV-swarm coverage path planning."""

__version__ = "0.1.0"
