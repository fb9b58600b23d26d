"""Where numba caches the compiled kernels: a folder per hash of the sources that go into them.

numba's ``cache=True`` keys a kernel's cache on the kernel's own file: a kernel that inlines a
function of another module (the terms of `sma_gym.model_terms` in `sma_gym.model`'s kernels, the
reward of `sma_gym.rewards` in `sma_gym.env_kernel`'s) would go on loading its old machine code
after an edit of that function. `configure`, run by ``import sma_gym`` before any kernel is
compiled, points ``NUMBA_CACHE_DIR`` at ``sma_gym/__pycache__/numba/<hash>``, the hash of every
file of ``KERNEL_SOURCES``: an edit of any of them compiles into a fresh folder. A
``NUMBA_CACHE_DIR`` set by the user is left as it is (the cache is then theirs to clear); numba
caches the cached functions of other packages in the same process there too.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

__all__ = ["KERNEL_SOURCES", "cache_dir", "configure", "source_hash"]

# Every file whose functions numba compiles, or that a compiled function inlines (relative to
# the folder that holds sma_gym/ and observers/); tests/test_kernel_cache.py checks the list.
KERNEL_SOURCES = (
    "sma_gym/model_terms.py",
    "sma_gym/model.py",
    "sma_gym/physics.py",
    "sma_gym/rewards.py",
    "sma_gym/env_kernel.py",
    "sma_gym/identification.py",
    "observers/kernel.py",
    "observers/core.py",
    "observers/hybrid.py",
    "observers/vector.py",
    "observers/wrapper.py",
)
ROOT = Path(__file__).resolve().parents[1]
OURS = "SMA_GYM_NUMBA_CACHE_DIR"  # the NUMBA_CACHE_DIR that configure set (not the user)


def source_hash(root: Path = ROOT, sources: tuple[str, ...] = KERNEL_SOURCES) -> str:
    """The first 16 hex digits of the SHA-256 of the ``sources`` under ``root`` (names and bytes)."""
    digest = hashlib.sha256()
    for name in sources:
        digest.update(name.encode() + b"\0")
        digest.update((root / name).read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def cache_dir(root: Path = ROOT, sources: tuple[str, ...] = KERNEL_SOURCES) -> Path:
    """The numba cache folder of the kernels of the sources under ``root``."""
    return root / "sma_gym" / "__pycache__" / "numba" / source_hash(root, sources)


def configure() -> None:
    """Point NUMBA_CACHE_DIR at `cache_dir`, unless the user set it; nothing where the sources
    cannot be read (numba then keeps its own default)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given is not None and given != os.environ.get(OURS):
        return  # the user's folder
    try:
        folder = str(cache_dir())
    except OSError:
        return
    os.environ["NUMBA_CACHE_DIR"] = os.environ[OURS] = folder  # worker processes inherit both
    if "numba" in sys.modules:  # imported before sma_gym: numba reads its settings again
        sys.modules["numba"].config.reload_config()
