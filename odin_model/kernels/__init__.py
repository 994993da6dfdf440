"""The FMUs' hot paths written out on Python floats.

Small fixed-size numpy arrays cost about a microsecond per operation; the same
expressions on Python floats run 5-15 times faster (docs/performance.md). The
modules here are those expressions for the inner loops of the FMUs:

* :mod:`.plant`: the derivative of (A.1) with current and (1), and the RK4 step;
* :mod:`.control`: the region function (22), e_B (8), both control laws (9)-(11) and the
  baseline, with the terms of tau, and the unsaturated allocation;
* :mod:`.reference`: samples of the lawnmower reference.

They are not a second home of the model: the matrix forms in :mod:`odin_model.dynamics`,
:mod:`odin_model.kinematics`, :mod:`odin_model.region`, :mod:`odin_model.control`,
:mod:`odin_model.thrusters` and :mod:`odin_model.reference` stay the readable reference,
and ``tests/test_kernels.py`` asserts that every kernel equals them to rounding over many
states (random, large and wrapped angles, saturated thrusters, both signs of f). The
constants a kernel needs are taken from those modules' objects (a ``PlantModel``, the
thruster matrix, ...), never restated.
"""
