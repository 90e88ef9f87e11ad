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


import gc  # noqa: E402

import pytest  # noqa: E402

# XLA's CPU backend maps three memory regions (code, read-only data, data) for every kernel of every
# program it compiles, and keeps them while the program is cached. A test worker compiles hundreds
# of programs (a climb chunk alone adds about a thousand mappings), so by the end of a run it came
# near Linux's default limit of 65,530 mappings a process (vm.max_map_count), where an mmap fails
# and LLVM aborts the worker inside backend_compile ("Fatal Python error: Aborted"; measured: a
# worker at 46,000 mappings after 10 minutes of the suite). Dropping JAX's caches once a worker
# holds many mappings frees them; the next test compiles what it needs again.
_MAX_MAPPINGS = 20_000


def _mappings() -> int:
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux: no such limit to keep away from
        return 0


@pytest.fixture(autouse=True)
def _keep_the_compiled_programs_below_the_mapping_limit():
    yield
    if _mappings() > _MAX_MAPPINGS:
        jax.clear_caches()
        gc.collect()
