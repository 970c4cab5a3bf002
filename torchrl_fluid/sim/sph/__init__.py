"""The 2D weakly compressible SPH solver.

Modules: :mod:`.config` (its settings and substep count, the paper's SPH
ranges), :mod:`.simulator` (its kernels), :mod:`.kernels` (the cubic spline in
Taichi and torch), :mod:`.boundary` (boundary particles, their volumes and
calibration, in torch).
"""
