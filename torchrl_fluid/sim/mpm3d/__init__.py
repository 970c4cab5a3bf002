"""The 3D MLS-MPM simulator: water, actuated spouts and rigid spheres in a box.

Modules: :mod:`.config` (what fixes its fields and kernels, Table 10's
bounds), :mod:`.params` (per-scene parameters), :mod:`.layout` (initial
state), :mod:`.fluid` (the water's MPM funcs), :mod:`.balls` (the spheres'
surfaces and spin), :mod:`.spouts` (emission, spout motion, recycling of
drained water), :mod:`.simulator` (the class composing them), :mod:`.state`
(what it reports), :mod:`.render` (frames).
"""
