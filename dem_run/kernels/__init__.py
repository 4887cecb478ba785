"""numba kernels of the DEM engine: only ``@njit(cache=True)`` functions over arrays and scalars.

``contact``: pair force laws (Hertz–Mindlin, EDEM JKR, hysteretic JKR), ``neighbors``: cell list + Verlet skin,
``mesh``: sphere–triangle closest points and mesh topology, ``integrate``: the step loop ``run_steps``.
"""
