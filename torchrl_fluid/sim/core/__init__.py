"""What every simulator shares, whatever its solver or dimension.

Modules: :mod:`.runtime` (the process's one Taichi runtime), :mod:`.batching`
(scene ids, reset, step, pause, state read-out), :mod:`.commands` (command
checks), :mod:`.records` (the base of parameter and state records),
:mod:`.params` (uniform draws and validation steps of scene parameters),
:mod:`.checks` (config and value checks), :mod:`.divergence` (the error and
reason codes), :mod:`.ti_math` (small Taichi funcs), :mod:`.rigid`
(rigid-ball contacts and integration, 2D and 3D), :mod:`.mpm` (the MLS-MPM
layouts, phases and ball coupling, 2D and 3D), :mod:`.layout` (initial-layout
helpers), :mod:`.observation` (velocity fields on a common grid),
:mod:`.palette` (render colours).
"""
