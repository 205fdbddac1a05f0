"""Resumable run directories: skip only a complete run of the same config; never mix configs."""

import json
import os

import pytest

from gpbal.pipeline.evaluate import run_evaluate
from gpbal.pipeline.resume import MARKER_FILE, differing_keys

SMALL = ["eval.n_runs=1", "eval.duration=0.2", "eval.progress=false", "eval.figures=false", "logger=none"]


def test_differing_keys_are_dotted_and_sorted():
    a = {"eval": {"duration": 1.0, "n_runs": 2}, "seed": 0}
    b = {"eval": {"duration": 2.0, "n_runs": 2}, "seed": 1, "extra": {"x": 1}}
    assert differing_keys(a, b) == ["eval.duration", "extra.x", "seed"] and differing_keys(a, a) == []


def test_same_config_skips_and_restores_the_hydra_files(cfg_of, tmp_path):
    hydra = tmp_path / ".hydra"
    hydra.mkdir()
    (hydra / "config.yaml").write_text("what: produced the results\n")
    first = run_evaluate(cfg_of("evaluate", SMALL), str(tmp_path))
    stamp = os.path.getmtime(tmp_path / "results.json")
    (hydra / "config.yaml").write_text("what: a later invocation\n")  # as Hydra does before the task runs
    # logger / progress differ: how a run is shown, not what it computes
    again = run_evaluate(cfg_of("evaluate", [*SMALL, "logger=csv", "eval.progress=true"]), str(tmp_path))
    assert again == first and os.path.getmtime(tmp_path / "results.json") == stamp
    assert (hydra / "config.yaml").read_text() == "what: produced the results\n"
    assert not (tmp_path / "metrics.csv").exists()


def test_different_config_is_an_error_naming_the_keys_unless_forced(cfg_of, tmp_path):
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("what: produced the results\n")
    run_evaluate(cfg_of("evaluate", SMALL), str(tmp_path))
    (tmp_path / ".hydra" / "config.yaml").write_text("what: a later invocation\n")
    with pytest.raises(ValueError, match=r"different config \(eval.duration: 0.2 -> 0.4, eval.n_runs: 1 -> 2\)"):
        run_evaluate(cfg_of("evaluate", [*SMALL, "eval.duration=0.4", "eval.n_runs=2"]), str(tmp_path))
    assert (tmp_path / ".hydra" / "config.yaml").read_text() == "what: produced the results\n"
    with pytest.raises(ValueError, match=r"data.seed: 0 -> 1, data.split_seed: 0 -> 1, .* \(\+2 more\)"):
        run_evaluate(cfg_of("evaluate", [*SMALL, "seed=1"]), str(tmp_path))
    forced = run_evaluate(cfg_of("evaluate", [*SMALL, "eval.duration=0.4", "eval.skip_existing=false"]),
                          str(tmp_path))
    assert forced["duration_s"] == 0.4
    assert json.loads((tmp_path / "results.json").read_text())["duration_s"] == 0.4
    assert "duration: 0.4" in (tmp_path / "run_config.yaml").read_text()


def test_interrupted_run_is_redone_with_all_outputs(cfg_of, tmp_path):
    args = [*SMALL, "eval.figures=true"]
    run_evaluate(cfg_of("evaluate", args), str(tmp_path))
    # killed after results.json, before the figures and the marker
    os.remove(tmp_path / MARKER_FILE)
    os.remove(tmp_path / "fig_single_run.png")
    stamp = os.path.getmtime(tmp_path / "results.json")
    run_evaluate(cfg_of("evaluate", args), str(tmp_path))
    assert (tmp_path / "fig_single_run.png").exists() and os.path.getmtime(tmp_path / "results.json") > stamp
    marker = json.loads((tmp_path / MARKER_FILE).read_text())
    assert {"results.json", "rollouts.npz", "fig_single_run.png"} <= set(marker["outputs"])
