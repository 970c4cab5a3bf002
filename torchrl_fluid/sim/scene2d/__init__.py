"""The 2D scenes both 2D solvers share: a unit-square tank of water, up to ``max_balls`` discs, one spoon.

Modules: :mod:`.config` (the shared settings, Table 9's bounds),
:mod:`.params` (per-scene parameters and their ranges), :mod:`.layout`
(initial water, balls and spoon), :mod:`.spoon` (spoon geometry in torch),
:mod:`.rigid` (spoon and disc funcs in Taichi), :mod:`.scenes` (the host side
of both solvers: fields, reset, command, state), :mod:`.state` (what a 2D
simulator reports), :mod:`.render` (frames), :mod:`.scripted` (the
hand-designed scoop).
"""
