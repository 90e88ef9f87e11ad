import os

os.environ.setdefault("MPLBACKEND", "Agg")
# the CLI's persistent XLA cache (~/.cache/tether_jax/xla) stays out of the tests: commands run
# in-process by main() would otherwise turn it on for the whole worker and share the user's folder
os.environ.setdefault("TETHER_JAX_COMPILE_CACHE", "0")

# One persistent XLA cache for the whole run, new each run: the two xdist workers (which inherit
# this environment from the controller, where this file runs first), and every process the tests
# start (the CLI in a subprocess, the notebooks' kernels, the leak workers) load a program that
# another has compiled instead of compiling it again. Nothing is kept between runs (the folder is
# removed when the run that made it ends), so a fresh clone pays the same as it did before.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    _cache = tempfile.mkdtemp(prefix="tether_jax_test_xla.")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ.update(
        JAX_COMPILATION_CACHE_DIR=_cache,
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from helpers import import_every_module  # noqa: E402

# every module imported now, before any test monkeypatches a function that a module binds at import
import_every_module()
