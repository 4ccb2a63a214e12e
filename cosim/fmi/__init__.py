"""FMUs as slaves: the one slave interface and the modules that call FMI.

- :mod:`.description`: an FMU's modelDescription read and checked, no binary loaded;
- :mod:`.slave`: the :class:`~.slave.Slave` interface the algorithm and the execution
  use, and :class:`~.slave.FMUSlave`, the code the FMI bindings share;
- one binding per FMI version, :mod:`.fmi2` and :mod:`.fmi3` (with :mod:`.slave` the
  only modules that call FMI, through fmpy);
- :mod:`.importer`: the binding of an FMU's version, instantiated (:func:`~.importer.load_slave`).
"""
