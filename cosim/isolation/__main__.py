"""``python -m walkassist.cosim.isolation SHM_FD ...``: a spawned worker process (see
:func:`.worker.main`).

The entry point is this module, which nothing imports, rather than ``python -m
walkassist.cosim.isolation.worker``: the master imports the worker module with the
package, and runpy warns when the module it runs is already in ``sys.modules``.
"""

from .worker import main

main()
