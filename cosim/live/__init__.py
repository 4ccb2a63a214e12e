"""A run at the wall clock's pace, seen live.

- :mod:`.realtime`: pacing master time to the wall clock (an observer);
- :mod:`.server`: the Foxglove WebSocket sink beside the MCAP file;
- :mod:`.cli_serve`: ``walkassist serve``, a recording replayed to live clients.
"""
