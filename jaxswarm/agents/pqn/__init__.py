"""The vectorised Q(lambda) learner in the style of PQN: config, network, training."""
