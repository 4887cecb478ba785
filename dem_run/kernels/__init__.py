"""numba kernels of the DEM engine: only ``@njit(cache=True)`` functions over arrays and scalars.

``contact``: pair force laws (Hertz–Mindlin, EDEM JKR, hysteretic JKR), ``neighbors``: cell list + Verlet skin,
``mesh``: sphere–triangle closest points and the contact rule, ``integrate``: the step loop ``run_steps``.
"""

import os

_KERNEL_FILES = ("contact.py", "mesh.py", "neighbors.py", "integrate.py")


def _sync_mtimes():
    """Give every kernel file the newest modification time among them.

    numba's on-disk cache is stamped with the (mtime, size) of the one file a function is defined in, so editing
    ``contact.py`` would leave ``integrate.run_steps`` (which inlines it) running stale cached code. With equal
    mtimes, an edit to any kernel file invalidates the cache of all of them. Read-only installs are left alone.
    """
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        paths = [os.path.join(here, f) for f in _KERNEL_FILES]
        stamps = [os.stat(p).st_mtime_ns for p in paths]
        newest = max(stamps)
        for p, t in zip(paths, stamps, strict=True):
            if t != newest:
                os.utime(p, ns=(newest, newest))
    except OSError:
        pass


_sync_mtimes()
