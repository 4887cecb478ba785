"""dem-run: multi-sphere DEM (Hertz-Mindlin + JKR) of a soil bin and a moving planter mesh."""

import os
import sys


def prefer_non_tbb_threading() -> None:
    """Ask numba for OpenMP first, then its workqueue, TBB last, unless the user chose a layer.

    Done when ``dem_run`` is imported, not only with the kernels: numba fixes its layer at the first parallel
    call or ``numba.set_num_threads``, and a script that sets the thread count before it builds an engine would
    otherwise get TBB where Debian's LIGGGHTS package installed one. TBB hangs at exit after an interrupt
    (dem_run.kernels), and its parallel regions cost ~5-120 us each here against ~1 us with OpenMP (a step has
    five), which made a 2-thread step of the 20k bed ~20 % slower (docs/dem_performance.md).
    """
    if "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ:
        return
    if "numba" not in sys.modules:
        os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp workqueue tbb"  # read when numba is imported
        return
    from numba.core import config

    if config.THREADING_LAYER == "default":
        config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]


prefer_non_tbb_threading()
