"""The MCAP recording format of a run: the one home of its topics, metadata records,
writer, reader and recovery.

- :mod:`.writer`: the chunked MCAP writer (chunks closed by time as well as size);
- :mod:`.reader`: :func:`load_run` -> :class:`Run`, the signals of a recording;
- :mod:`.recover`: ``walkassist recover``, the recording of a killed run with indexes.
"""
