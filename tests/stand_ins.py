"""Stand-ins shared by tests that need consistent but not meaningful inputs."""
from omninav_jax.text.embedding import hash_encode as fake_encode  # noqa: F401  (no sentence model load)
