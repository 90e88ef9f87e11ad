import os

os.environ.setdefault("MPLBACKEND", "Agg")
# the CLI's persistent XLA cache (~/.cache/tether_jax/xla) stays out of the tests: commands run
# in-process by main() would otherwise turn it on for the whole worker and share the user's folder
os.environ.setdefault("TETHER_JAX_COMPILE_CACHE", "0")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from helpers import import_every_module  # noqa: E402

# every module imported now, before any test monkeypatches a function that a module binds at import
import_every_module()
