"""The kernels' Python, run as Python: a subset of the kernel tests with ``NUMBA_DISABLE_JIT=1`` in a subprocess.

Compiled kernels hide their source from coverage and from Python's own checks (index errors, integer types,
math domain errors). With numba's JIT off the same functions run as plain Python; the subset is the smallest
cases: the JKR law and its root, the contact force against the independent reference, the closest point on a
triangle, the watch's causes, and the golden scene (every kernel of the step loop, compared with the file the
compiled kernels match).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SUBSET = [
    "tests/test_dem_run_jkr.py",
    "tests/test_dem_run_contact.py",
    "tests/test_dem_run_mesh.py::test_closest_point_matches_reference",
    "tests/test_dem_run_integrate.py::test_watch_escape",
    "tests/test_dem_run_integrate.py::test_watch_overlap",
    "tests/test_dem_run_golden.py",
]


def test_kernel_tests_pass_without_jit():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    env.pop("NUMBA_CACHE_DIR", None)  # nothing is compiled, nothing to cache
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x", *SUBSET],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert " passed" in proc.stdout and "skipped" not in proc.stdout.splitlines()[-1]
