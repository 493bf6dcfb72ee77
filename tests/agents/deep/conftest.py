"""The deep-RL tests need the optional extra (`make drl`; `make test` installs it)."""

import pytest

for module in ("jax", "optax", "gymnasium", "highway_env"):
    pytest.importorskip(module, reason="the deep-RL extra is not installed (make drl)")
