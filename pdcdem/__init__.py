"""pdcdem: MPI-parallel 2D Distributed Contact DEM (Cummins & Cleary) and standard DEM."""
import hashlib
import os
from pathlib import Path

__version__ = "0.1.0"


def _kernel_cache_dir() -> str:
    # numba's cache notices edits of a kernel's own file but not of the helpers it inlines
    # from other files, so the cache folder is keyed by a hash of all kernel sources.
    digest = hashlib.sha1()
    here = Path(__file__).parent
    for src in sorted([*(here / "physics").glob("*.py"), *(here / "contact").glob("*.py")]):
        digest.update(src.read_bytes())
    base = os.environ.get("PDCDEM_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "pdcdem")
    return os.path.join(base, f"numba-{__version__}-{digest.hexdigest()[:12]}")


# Set before numba is imported: every MPI rank after the first loads the compiled kernels.
if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = _kernel_cache_dir()
