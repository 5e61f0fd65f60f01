"""The paper's learner (Puente-Castro et al. 2021): config, network, replay, fit, training."""
