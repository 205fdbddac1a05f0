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


def test_paths_are_not_the_experiment(cfg_of, tmp_path):
    """The same run from another working directory or with another GP cache is the same run (skipped)."""
    first = run_evaluate(cfg_of("evaluate", SMALL), str(tmp_path / "run"))
    again = run_evaluate(cfg_of("evaluate", [*SMALL, f"paths.root_dir={tmp_path}", f"paths.cache_dir={tmp_path}/c"]),
                         str(tmp_path / "run"))
    assert again == first


def test_a_forced_rerun_leaves_no_output_of_the_old_run(cfg_of, tmp_path):
    run_evaluate(cfg_of("evaluate", [*SMALL, "eval.figures=true"]), str(tmp_path))
    assert (tmp_path / "fig_single_run.png").exists()
    run_evaluate(cfg_of("evaluate", [*SMALL, "eval.duration=0.4", "eval.skip_existing=false"]), str(tmp_path))
    assert not list(tmp_path.glob("fig_*.png"))  # eval.figures=false: the old figures went with the old run
    assert json.loads((tmp_path / "results.json").read_text())["duration_s"] == 0.4
    assert json.loads((tmp_path / MARKER_FILE).read_text())["outputs"] == ["results.json", "rollouts.npz"]


@pytest.mark.parametrize("damage", ["results.json", "run_config.yaml", MARKER_FILE])
def test_a_damaged_finished_run_is_named_and_run_again(cfg_of, tmp_path, caplog, damage):
    first = run_evaluate(cfg_of("evaluate", SMALL), str(tmp_path))
    text = (tmp_path / damage).read_text()
    (tmp_path / damage).write_text(text[: len(text) // 2] + "\n: [")
    again = run_evaluate(cfg_of("evaluate", SMALL), str(tmp_path))
    assert again["metrics"] == first["metrics"]
    assert json.loads((tmp_path / "results.json").read_text())["metrics"] == first["metrics"]
    assert damage in caplog.text or "damaged" in caplog.text


TRAIN = ["logger=none", "data.collector.n_swings=12", "data.n_train=60", "data.n_test=20",
         "gp.fit.progress_bar=false", "gp.fit.restarts=1",
         "gp.fit.mode_starts=false"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A finished training run directory (small pool, small GPs)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from gpbal.config.schema import register_configs
    from gpbal.pipeline.train import run_train

    register_configs()
    GlobalHydra.instance().clear()
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "conf")
    out = tmp_path_factory.mktemp("train")
    with initialize_config_dir(config_dir=root, version_base="1.3"):
        run_train(compose("train", overrides=TRAIN), str(out))
    GlobalHydra.instance().clear()
    return out


def _stamps(d):
    return {n: os.path.getmtime(d / n) for n in ("gp.ckpt", "dataset.npz", "train_metrics.json")}


def test_train_refuses_another_config_and_skips_the_same(cfg_of, trained):
    """train.py treats its run directory as evaluate does: nothing it wrote is silently replaced."""
    from gpbal.pipeline.train import run_train

    stamps = _stamps(trained)
    with pytest.raises(ValueError, match=r"different config \(robot.mismatch: 'none' -> 'vendor_gap'\).*"
                                         r"skip_existing=false to replace it"):
        run_train(cfg_of("train", [*TRAIN, "robot.mismatch=vendor_gap"]), str(trained))
    again = run_train(cfg_of("train", [*TRAIN, "gp.fit.progress_bar=true"]), str(trained))
    assert _stamps(trained) == stamps and again["robot"] == "furuta"


def test_train_refuses_outputs_of_an_unknown_config(cfg_of, tmp_path):
    from gpbal.pipeline.train import run_train

    (tmp_path / "gp.ckpt").write_bytes(b"a fit made before configs were stored")
    with pytest.raises(ValueError, match=r"holds outputs \(gp.ckpt\) of a run whose config is not stored"):
        run_train(cfg_of("train", TRAIN), str(tmp_path))
    assert (tmp_path / "gp.ckpt").read_bytes() == b"a fit made before configs were stored"


def test_results_record_the_checkpoints_data_not_the_configs(cfg_of, trained, tmp_path):
    """checkpoint=PATH: results.json says what the GPs were trained on (the checkpoint's), whatever data / gp
    keys the evaluation config carries."""
    ckpt = trained / "gp.ckpt"
    res = run_evaluate(cfg_of("evaluate", [*SMALL, "controller=gpmpc", f"checkpoint={ckpt}", "gp.hypers=fixed",
                                           "data.n_train=800", "data.split_seed=7", "gp.fit.prior=saas",
                                           "eval.theorem1=false"]), str(tmp_path))
    assert res["controller_info"]["data"] == {"n_train": 60, "seed": 0, "split_seed": 0, "fit_seed": 0,
                                              "hypers": "fit", "fit_prior": "none", "mode_starts": False,
                                              "screen_n": 300}
    assert (res["seeds"]["split"], res["seeds"]["data"]) == (0, 0)
