"""ODIN AUV model and control laws as pure functions.

Modules: :mod:`params` (constants), :mod:`kinematics` (eq. 1), :mod:`dynamics`
(A.1-A.3), :mod:`thrusters` (thruster matrix, allocation), :mod:`names` (FMU
variable names). :mod:`fmu_support` is the thin pythonfmu adapter; no physics
module imports it.

This package is copied into every FMU under a unique name (fmus/build.py), so it
must use relative imports only.
"""

__version__ = "0.1.0"
