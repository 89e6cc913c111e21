"""The inconsistency study (examples/kitti/study.py) and the demo's trivial rows, at toy scale."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from examples.kitti import study


def test_poses_cells_resume_and_report(tmp_path: Path) -> None:
    levels = [("exposure", 0.0), ("exposure", 0.5)]
    rows = ["baseline", "epipolar"]
    r = study.run_poses(tmp_path, [0], rows, snippets=1, size=(32, 104), steps=3, levels=levels)
    assert set(r) == {f"{study._name(*lv)}|{row}|0" for lv in levels for row in rows}
    for cell in r.values():
        assert cell["rotation_deg"] >= 0 and cell["direction_deg"] >= 0
    # The same data and start: the rows differ only by their terms.
    before = (tmp_path / "poses.json").read_text()
    study.run_poses(tmp_path, [0], rows, snippets=1, size=(32, 104), steps=3, levels=levels)
    assert (tmp_path / "poses.json").read_text() == before  # finished cells are not redone
    text = study.report(tmp_path)
    assert "exposure=0.5" in text and "baseline" in text
    assert (tmp_path / "study_poses.png").stat().st_size > 0
    summary = json.loads((tmp_path / "study.json").read_text())
    assert summary["poses"]["exposure=0.5"]["epipolar/rotation_deg"][1] == 0.0  # one seed


def test_train_report_has_trivial_rows(tmp_path: Path) -> None:
    def cell(seed: int, value: float) -> dict:
        rows = {c: {"abs_rel": 0.3 + seed / 100, "a1": 0.5, "ate3": 0.02, "ate5": 0.03}
                for c in ("baseline", "mask")}
        # The demo's layout: depth metrics per cap.
        trivial = {"depth": {"cap 80 m": {"abs_rel": 0.42, "a1": 0.35}, "cap 50 m": {}},
                   "pose": {"ate3_mean": 0.011, "ate5_mean": 0.022}}
        return {"knob": "exposure", "value": value, "seed": seed, "rows": rows,
                "trivial": trivial, "wall_s": 1.0}

    cells = {f"exposure={v}|{s}": cell(s, v) for s in (0, 1, 2) for v in (0.0, 0.5)}
    (tmp_path / "train.json").write_text(json.dumps(cells))
    text = study.report(tmp_path)
    assert "0.310 ± 0.008" in text  # mean ± population std over the three seeds
    assert "constant depth / straight-ahead motion" in text and "0.420" in text
    assert (tmp_path / "study_train.png").stat().st_size > 0


def test_log_ticks_are_plain_numbers_inside_the_axis() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    try:
        ax.set_yscale("log")
        for lo, hi, want in ((0.035, 0.16, ["0.04", "0.05", "0.07", "0.1", "0.15"]),
                             (0.41, 0.43, ["0.41", "0.43"])):  # narrower than one step
            ax.set_ylim(lo, hi)
            study._log_ticks(ax)
            assert [t.get_text() for t in ax.get_yticklabels()] == want
            assert ax.get_ylim() == pytest.approx((lo, hi))
    finally:
        plt.close(fig)


def test_row_variants_parse_and_report_after_the_papers_rows(tmp_path: Path) -> None:
    import argparse
    from dataclasses import replace

    from geomloss.objective import ABLATIONS

    assert study.row_config("mask") is ABLATIONS["mask"]
    assert study.row_config("mask:projected") == replace(ABLATIONS["mask"],
                                                         depth_variant="projected")
    for bad in ("mask:", "mask:exact", "nope", "nope:projected"):
        with pytest.raises(argparse.ArgumentTypeError):
            study._row(bad)
    # A variant cell met first still comes after the paper's rows, under its own label.
    cells = {f"exposure={v}|{row}|{s}": {
        "knob": "exposure", "value": v, "row": row, "seed": s, "rotation_deg": 0.1,
        "direction_deg": 1.0 + s + (row == "mask:projected"), "matches_per_pair": 30.0}
        for row in ("mask:projected", "baseline", "mask") for v in (0.0, 0.5) for s in (0, 1)}
    (tmp_path / "poses.json").write_text(json.dumps(cells))
    text = study.report(tmp_path)
    assert "| level | baseline | mask | mask (exact depth) |" in text
    assert "| exposure=0.5 | 1.500 ± 0.500 | 1.500 ± 0.500 | 2.500 ± 0.500 |" in text
    summary = json.loads((tmp_path / "study.json").read_text())
    assert summary["poses"]["exposure=0.0"]["mask:projected/direction_deg"] == [2.5, 0.5]
    assert (tmp_path / "study_poses.png").stat().st_size > 0
    rows = study._rows(list(cells.values()))
    assert study._row_style("mask:projected", rows) == {"color": "C1", "ls": "--", "mfc": "white"}
    assert study._row_style("mask", rows) == {"color": "C1"}  # the paper's rows: as before
    with pytest.raises(SystemExit):  # the train stage takes the paper's rows only
        study.main(["train", "--out", str(tmp_path), "--config", "mask:projected"])
