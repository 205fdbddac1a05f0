"""gpbal.publish: the README's and docs/results.md's tables come from a reproduction's output."""

import csv
import json

import pytest

from gpbal.publish import publish, readme_table, replace_block

FIELDS = ["robot", "mismatch", "trajectory", "controller", "point", "runs", "falls", "rmse_theta_deg",
          "rmse_alpha_deg"]


def rows():
    cells = [("none", "composite_sine", "eic", 8.671, 1.762), ("none", "composite_sine", "gpmpc", 4.1154, 0.3142),
             ("vendor_gap", "composite_sine", "eic", 21.63, 6.43),
             ("vendor_gap", "composite_sine", "gpmpc", 2.74, 0.089),
             ("none", "square_wave", "eic", 24.25, 6.69), ("none", "square_wave", "oracle", 6.0, 0.1)]
    return [dict(zip(FIELDS, ["furuta", m, t, c, "", "96", "0", th, al], strict=True)) for m, t, c, th, al in cells]


def test_readme_table_is_the_paper_beside_ours_per_cell():
    table = readme_table(rows(), "furuta", ("rmse_theta_deg", "rmse_alpha_deg"), ("{:.2f}", "{:.3g}"))
    assert table.splitlines()[2:] == [
        "| composite sine, nominal | 11.4 → 4.2 / 1.6 → 1.5 | 8.67 → 4.12 / 1.76 → 0.314 | 0/96 / 0/96 |",
        "| composite sine, vendor gap | — | 21.63 → 2.74 / 6.43 → 0.089 | 0/96 / 0/96 |",
    ]  # the square wave has no GP row: no line


def make_out(tmp_path, quick=False):
    sweep = tmp_path / "out" / "table1"
    sweep.mkdir(parents=True)
    with open(sweep / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows())
    (sweep / "0_x").mkdir()
    (sweep / "0_x" / "results.json").write_text(json.dumps({"code": {"commit": "abc1234"}}))
    report = {"commit": "abc1234", "started": "2026-12-22 05:00", "command": "gpbal-reproduce --only table1",
              "quick": quick, "experiments": {"table1": {"sweep": str(sweep), "wall_min": 61.5,
                                                         "markdown": "### furuta\n\n| full table |\n"}}}
    (tmp_path / "out" / "reproduce.json").write_text(json.dumps(report))
    readme, results = tmp_path / "README.md", tmp_path / "results.md"
    readme.write_text("# x\n\n<!-- gpbal-reproduce:table1 -->\nold\n<!-- /gpbal-reproduce:table1 -->\n\ntail\n")
    results.write_text("a\n<!-- gpbal-reproduce:table1 -->\n<!-- /gpbal-reproduce:table1 -->\n"
                       "<!-- gpbal-reproduce:table2 -->\nkept\n<!-- /gpbal-reproduce:table2 -->\n")
    return tmp_path / "out", readme, results


def test_publish_replaces_the_blocks_of_the_experiments_run(tmp_path):
    out, readme, results = make_out(tmp_path)
    assert publish(str(out), str(readme), str(results)) == ["results.md: table1", "README.md: table1"]
    text = readme.read_text()
    assert "old" not in text and text.endswith("tail\n") and "| composite sine, nominal | 11.4 → 4.2" in text
    assert "at abc1234, 2026-12-22 05:00 UTC (61.5 min)." in text
    doc = results.read_text()
    assert "| full table |" in doc and "kept" in doc  # table2's block was not run: left as it was


def test_publish_refuses_a_quick_run_and_a_missing_block_before_writing(tmp_path):
    out, readme, results = make_out(tmp_path, quick=True)
    with pytest.raises(ValueError, match="--quick reproduction"):
        publish(str(out), str(readme), str(results))
    out, readme, results = make_out(tmp_path / "b")
    readme.write_text("# no block\n")
    before = results.read_text()
    with pytest.raises(ValueError, match="README.md has no block <!-- gpbal-reproduce:table1 -->"):
        publish(str(out), str(readme), str(results))
    assert results.read_text() == before  # nothing written: the README's block was missing


def test_replace_block_keeps_everything_around_it():
    text = "a <!-- gpbal-reproduce:t -->x<!-- /gpbal-reproduce:t --> b"
    assert replace_block(text, "t", "new") == "a <!-- gpbal-reproduce:t -->\nnew\n<!-- /gpbal-reproduce:t --> b"


def test_the_projects_docs_hold_the_blocks_publish_writes():
    from pathlib import Path

    from gpbal.publish import README_TABLES
    from gpbal.reproduce import EXPERIMENTS

    root = Path(__file__).resolve().parent.parent
    results, readme = (root / "docs" / "results.md").read_text(), (root / "README.md").read_text()
    for name in EXPERIMENTS:
        replace_block(results, name, "x", "docs/results.md")
    for name in README_TABLES:
        replace_block(readme, name, "x", "README.md")
