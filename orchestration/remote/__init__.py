"""Any FMU in its own process: ``odin-cosim serve`` and proxy FMUs (docs/remote.md).

* :mod:`.protocol`: the wire protocol (framing, messages, limits, the handshake), the one
  definition both sides use (the C proxy gets its numbers from it at compile time).
* :mod:`.backend`, :mod:`.server`: ``odin-cosim serve FMU --listen ADDR`` hosts an FMI 2.0
  co-simulation FMU and answers FMI calls over Unix sockets or TCP.
* :mod:`.proxy`: ``odin-cosim proxy FMU`` writes a proxy FMU whose binary (plain C,
  ``native/``) forwards every FMI call to a server, or to a backend process of its own.
* :mod:`.launcher`, :mod:`.client`: backend processes and the protocol from Python (the
  handles a master needs to watch and restart backends).
* :mod:`.scenarios`: a scenario with some of its instances behind proxies.
"""
