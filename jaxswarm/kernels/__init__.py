"""Hand-written XLA FFI kernels (C++ sources), built on first use: ``jaxswarm.kernels.build``."""
