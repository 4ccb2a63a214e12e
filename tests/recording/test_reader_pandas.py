"""``Run.to_pandas`` (recording/reader.py) and ``Recording.to_pandas`` (cosim/observer/recorder.py)
with the pandas extra, on a real run."""

from __future__ import annotations

import numpy as np
import pytest

from fmu_support import fmu_paths  # noqa: F401 (fixture)
from needs import require_module
from walkassist.app import run_scenario
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.recording.reader import load_run

pd = require_module("pandas", "by to_pandas: the pandas extra (test extra)")


@pytest.fixture(scope="module")
def flat16(fmu_paths, tmp_path_factory):  # noqa: F811
    path = tmp_path_factory.mktemp("pandas") / "flat16.mcap"
    fmu_dir = next(iter(fmu_paths.values())).parent
    result = run_scenario("paper-flat-16", fmu_dir=fmu_dir, stop_time=2.0, record=True,
                          observers=[McapObserver(path, significant_digits=None)])
    return path, result


def test_run_to_pandas(flat16):
    path, _ = flat16
    run = load_run(path)
    for component in ("walker", "human", "controller"):
        frame = run.to_pandas(component)
        series = run.components[component]
        assert frame.index.name == "t" and list(frame.columns) == list(series.signals)
        np.testing.assert_array_equal(frame.index.to_numpy(), series.time)
        for name in ("v", "F", "K_r"):
            if name in frame:
                np.testing.assert_array_equal(frame[name].to_numpy(),
                                              run[f"{component}.{name}"])
    assert run.to_pandas().shape == (201, len(run.components["walker"].signals))


def test_recording_to_pandas_matches_the_file(flat16):
    path, result = flat16
    frame = result.recording.to_pandas()
    run = load_run(path)
    assert frame.index.name == "t" and frame.shape[0] == 201
    np.testing.assert_allclose(frame.index.to_numpy(), run.time("walker"), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(frame["walker.x"].to_numpy(), run["walker.x"])
    np.testing.assert_array_equal(frame["controller.mode"].to_numpy(),
                                  run["controller.mode"])
