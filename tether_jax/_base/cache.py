"""Where tether_jax keeps its caches: the native kernel's library and JAX's compiled programs.

``$TETHER_JAX_CACHE`` if set, else ``$XDG_CACHE_HOME/tether_jax`` (``~/.cache/tether_jax``).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_root", "enable_compilation_cache"]

OFF = ("0", "false", "off", "no")


def cache_root() -> Path:
    """The per-user cache folder (not created here)."""
    if os.environ.get("TETHER_JAX_CACHE"):
        return Path(os.environ["TETHER_JAX_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tether_jax"


def enable_compilation_cache(path=None) -> Path | None:
    """Turn on JAX's persistent compilation cache (every compilation, however short) in ``path``.

    Default ``cache_root() / "xla"``; ``TETHER_JAX_COMPILE_CACHE=0`` turns it off
    (returns None). A repeated command then loads its programs instead of
    compiling them (benchmarks/RESULTS.md, the CLI start-up table).
    """
    if os.environ.get("TETHER_JAX_COMPILE_CACHE", "1").lower() in OFF:
        return None
    import jax

    folder = Path(path) if path is not None else cache_root() / "xla"
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
