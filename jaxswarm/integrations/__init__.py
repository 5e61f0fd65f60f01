"""Adapters to other ecosystems (optional extras): ``gymnax`` (gymnax/rejax)."""
