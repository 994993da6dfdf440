"""``python -m orchestration.remote serve FMU --listen ADDR``: the backend a proxy starts.

The same as ``odin-cosim serve`` (:func:`orchestration.remote.server.run`), without the
CLI's imports; the process leaves through :func:`orchestration.procs.run_and_exit` (it
has loaded an FMU).
"""

from orchestration.procs import run_and_exit
from orchestration.remote.server import main

run_and_exit(main)
