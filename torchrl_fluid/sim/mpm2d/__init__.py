"""The 2D MLS-MPM solver: :mod:`.config` (its settings and substep count), :mod:`.simulator` (its kernels)."""
