"""Other FMI tools: SSP export, the libcosim and Ecos runners, cross-check, benchmark.

:mod:`.ssp` (export a scenario as an ``.ssp``, swap a component, run an ``.ssp`` in our
master), :mod:`.external` (run an SSP in libcosim or Ecos, each in a subprocess),
:mod:`.crosscheck` (ours against theirs), :mod:`.bench` (speed and memory, side by
side). A new external tool goes into :mod:`.external` and its :data:`~.external.TOOLS`.
"""
