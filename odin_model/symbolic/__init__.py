"""The model's one symbolic source and the generator of its kernels (build time only).

:mod:`.model` writes every equation the FMUs evaluate as SymPy expressions;
:mod:`.codegen` prints them as straight-line Python on floats and as C (the same operations
in the same order, so both give the same doubles); :mod:`.generate` writes the generated
files and checks that they are current. SymPy is needed to regenerate the kernels, never to
run an FMU: nothing outside this package imports it.
"""
