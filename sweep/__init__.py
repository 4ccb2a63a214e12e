"""Parameter studies above the master and the analysis: ``walkassist sweep`` runs each
point of a study on Dask (:mod:`.study`); ``walkassist analyze-study`` draws the summary
figures of its results (:mod:`.summary`).
"""
