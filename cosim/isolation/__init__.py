"""Isolated components: a slave whose FMU runs in a worker process of its own.

- :mod:`.master`: the master's side, :class:`~.master.IsolatedSlave` (the slave
  interface over a worker) and :func:`~.master.apply_isolation` (which components);
- :mod:`.worker`: the worker process, which loads the FMU through the in-process binding
  (started by fork, or as ``python -m walkassist.cosim.isolation``: :mod:`.__main__`);
- :mod:`.channel`: the shared-memory mailboxes between the two;
- :mod:`.cpu_latency`: the CPU wake-up latency request held while workers run.
"""
