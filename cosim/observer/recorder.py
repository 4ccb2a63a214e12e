"""The in-memory recorder: an observer that keeps every observed value of every step.

>>> rec = Recorder()
>>> # ... run with observers=[rec] ...
>>> rec.recording.signal("walker.x")     # ndarray, shape (n_samples,)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import ExecutionView, Observer

__all__ = ["Recording", "Recorder"]


class Recording:
    """Recorded values of a run.

    Attributes
    ----------
    time : ndarray, shape (n_samples,)
        Simulation time of each sample [s]: the initial values, then one per step.
    names : tuple of str
        ``"component.variable"`` of every recorded signal.
    """

    def __init__(self, time: np.ndarray, columns: dict[str, list[Any]]) -> None:
        self.time = time
        self._columns = columns
        self.names = tuple(columns)

    def signal(self, name: str) -> np.ndarray:
        """The samples of ``name`` (``"walker.x"``), shape (n_samples,)."""
        try:
            col = self._columns[name]
        except KeyError:
            raise KeyError(f"no recorded signal {name!r}") from None
        try:
            return np.asarray(col, dtype=float)
        except (TypeError, ValueError):
            return np.asarray(col, dtype=object)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signal(name)

    def __contains__(self, name: str) -> bool:
        return name in self._columns

    def to_pandas(self):
        """A ``pandas.DataFrame`` indexed by time [s] (requires pandas)."""
        import pandas as pd
        return pd.DataFrame({n: self.signal(n) for n in self.names},
                            index=pd.Index(self.time, name="t"))


class Recorder(Observer):
    """Observer that keeps all values in memory (the whole run; use for short runs)."""

    def __init__(self) -> None:
        self._time: list[int] = []
        self._rows: dict[str, list[list]] = {}
        self._names: dict[str, list[str]] = {}
        self._recording: Recording | None = None

    def simulation_initialized(self, view: ExecutionView, time_ns: int) -> None:
        self._names = {c: [v.name for v in info.variables]
                       for c, info in view.components.items()}
        self._rows = {c: [] for c in self._names}
        self._sample(view, time_ns)

    def step_complete(self, view: ExecutionView, step_size_ns: int, time_ns: int) -> None:
        self._sample(view, time_ns)

    def _sample(self, view: ExecutionView, time_ns: int) -> None:
        self._time.append(time_ns)
        for c, rows in self._rows.items():
            rows.append(list(view.values(c)))

    @property
    def recording(self) -> Recording:
        """The values so far, as a :class:`Recording`."""
        columns: dict[str, list] = {}
        for c, names in self._names.items():
            rows = self._rows[c]
            for j, n in enumerate(names):
                columns[f"{c}.{n}"] = [r[j] for r in rows]
        return Recording(np.asarray(self._time, dtype=np.int64) * 1e-9, columns)
