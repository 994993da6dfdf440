"""Which FMI version the FMU adapter binds to (odin_model/fmu_support).

2 in the source tree. ``odin-cosim build --fmi 3`` writes ``FMI_VERSION = 3`` into the
copy of this package that it vendors into each FMI 3.0 FMU (fmus/build.py).
"""

FMI_VERSION = 2
