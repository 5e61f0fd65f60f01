"""The learners, one folder each (its config, network and training), and what they share."""
