"""The claims table: each claim's test on runs whose answers are known."""

import json

from walkassist.analysis import paper
from walkassist.recording.reader import load_run

from recordings import active_segment_run, as_written, straight_run, write_recording


def _runs(tmp_path):
    active, md = as_written(active_segment_run())
    return {
        # 10 N: 80 % passive, but the active segment (2-3 s of 5 s) is not the approach
        "paper-flat-10": load_run(write_recording(tmp_path / "paper-flat-10.mcap", active,
                                                  metadata=md)),
        # 16 N: straight to the goal, passive, exact
        "paper-flat-16": load_run(write_recording(tmp_path / "paper-flat-16.mcap",
                                                  straight_run(F=16.0))),
    }


def test_claims_on_known_runs(tmp_path):
    rows = {r.number: r for r in paper.check_claims(_runs(tmp_path))}
    assert rows[1].reproduced is False and "used early" in rows[1].why
    assert "passive 80 %" in rows[1].observed
    # rms speed error 0.2/sqrt(5) = 0.089 m/s <= 0.1
    assert rows[2].reproduced is True and "0.0894" in rows[2].observed
    # heading misses by 0.1 rad > 0.05
    assert rows[3].reproduced is False
    assert rows[4].reproduced is True
    # flat-6 not recorded: not checked
    assert rows[5].reproduced is None and "paper-flat-6" in rows[5].observed
    assert all(rows[n].reproduced is None for n in (6, 7, 8, 9, 10))


def test_write_paper_tables_the_claims(tmp_path):
    _runs(tmp_path)
    claims = paper.write_paper(tmp_path, tmp_path / "report")
    text = open(claims).read()
    assert "2 of 10 claims reproduced" in text
    assert "![fig7](fig7_paths.png)" in text
    assert (tmp_path / "report" / "fig7_paths.png").stat().st_size > 10_000
    assert (tmp_path / "report" / "paper-flat-16" / "report.md").is_file()
    data = json.loads((tmp_path / "report" / "claims.json").read_text())
    assert [c["reproduced"] for c in data["claims"]][:4] == [False, True, False, True]


def test_the_constant_speed_band_claim(tmp_path):
    """Claim 10 compares each paper run with its ``-band`` twin (make paper records them)."""
    runs = {}
    for name in paper.SCENARIOS:
        for suffix in ("", "-band"):
            runs[name + suffix] = load_run(write_recording(tmp_path / f"{name}{suffix}.mcap",
                                                           straight_run(F=16.0)))
    row = {r.number: r for r in paper.check_claims(runs)}[10]
    assert row.reproduced is True and "needs no active mode" in row.why
    assert "paper-slope-16: active/fallback 0.00 s (without the band 0.00 s)" in row.observed
    del runs["paper-flat-6-band"]
    row = {r.number: r for r in paper.check_claims(runs)}[10]
    assert row.reproduced is None and "-band" in row.observed
