import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

from hypothesis import settings  # noqa: E402

# CI runs on 2 cores: keep property tests small but meaningful; no deadline (jit compiles).
settings.register_profile("ci", max_examples=40, deadline=None)
settings.load_profile("ci")
