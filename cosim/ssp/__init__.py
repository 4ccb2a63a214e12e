"""SSP 1.0 systems: the data model (:mod:`.system`), the reader (:mod:`.reader`), the
writer (:mod:`.writer`), the unit algebra (:mod:`.units`) and the checks against the FMUs
(:mod:`.checks`)."""
