"""The MCAP recording format of a run: the one home of its topics, metadata records,
writer, reader and recovery. It imports nothing of the master or the application.

- :mod:`.format`: topics and schema names, metadata record names, the component channel's
  JSON Schema, the lean ``walkassist.components`` record (encode and decode), value
  formatting;
- :mod:`.sink`: :class:`~.sink.MessageSink`, what a logger writes to, and
  :class:`~.sink.McapSink`, the file;
- :mod:`.writer`: the chunked MCAP writer (chunks closed by time as well as size);
- :mod:`.reader`: :func:`load_run` -> :class:`Run`, the signals of a recording;
- :mod:`.recover`: ``walkassist recover``, the recording of a killed run with indexes.

The reader's entry points are here too: ``from walkassist.recording import load_run``.
"""

from .reader import Run, load_run

__all__ = ["Run", "load_run"]
