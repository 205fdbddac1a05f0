"""One root seed: sub-seeds derive from it, stay overridable, reach every random draw and are recorded."""

import pytest

from gpbal.config.schema import validate
from gpbal.config.seeds import effective_seeds, resolve_seeds
from gpbal.pipeline.checkpoint import cache_key
from gpbal.pipeline.evaluate import run_evaluate

SMALL = ["eval.n_runs=2", "eval.duration=0.2", "eval.progress=false", "eval.figures=false", "logger=none"]


def test_sub_seeds_derive_from_the_root_and_stay_overridable(cfg_of):
    assert effective_seeds(cfg_of("evaluate", ["seed=7"])) == {"root": 7, "data": 7, "split": 7, "fit": 7,
                                                               "eval": [7]}
    cfg = cfg_of("evaluate", ["seed=7", "data.split_seed=3", "eval.seeds=[1,2]"])
    assert effective_seeds(cfg) == {"root": 7, "data": 7, "split": 3, "fit": 7, "eval": [1, 2]}
    assert "eval" not in effective_seeds(cfg_of("train", ["seed=2", "gp.fit.seed=5"])) and \
        effective_seeds(cfg_of("train", ["seed=2", "gp.fit.seed=5"]))["fit"] == 5
    resolve_seeds(cfg)
    assert (cfg.data.seed, cfg.data.split_seed, cfg.gp.fit.seed, list(cfg.eval.seeds)) == (7, 3, 7, [1, 2])


@pytest.mark.parametrize("override, message", [
    ("eval.seed=1", "eval.seed=1 does nothing: the run's seed is the top-level `seed`"),
    ("seed=-1", "seed must be a non-negative integer, got -1"),
    ("data.split_seed=-2", "data.split_seed must be a non-negative integer"),
])
def test_seed_keys_that_do_nothing_or_are_bad_fail_naming_them(cfg_of, override, message):
    cfg = cfg_of("evaluate", [override])
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        resolve_seeds(cfg)
        validate(cfg)


def test_cache_key_hashes_the_effective_seeds(cfg_of):
    key = lambda *o: cache_key(cfg_of("evaluate", ["controller=gpmpc", *o]))  # noqa: E731
    spelt = key("seed=0", "data.seed=0", "data.split_seed=0", "gp.fit.seed=0")
    assert key("seed=0") == spelt == key("seed=4", "data.seed=0", "data.split_seed=0", "gp.fit.seed=0")
    assert len({spelt, key("seed=1"), key("data.split_seed=1"), key("gp.fit.seed=1"), key("data.seed=1")}) == 5
    assert key("eval.seeds=[3]") == spelt  # initial conditions do not change the GPs


def test_cache_key_ignores_fit_fields_at_their_defaults(cfg_of):
    key = lambda *o: cache_key(cfg_of("evaluate", ["controller=gpmpc", *o]))  # noqa: E731
    base = key()
    # every GPFitSettings field is in conf/gp/default.yaml, so it is set without '+'; a default spelt out is no change
    assert key("gp.fit.restarts=4", "gp.fit.lr=0.05", "gp.fit.jitter=[1e-6,1e-4,1e-2]") == base
    assert len({base, key("gp.fit.restarts=8"), key("gp.fit.init_noise=0.1")}) == 3


def test_a_changed_fit_default_changes_the_key_and_the_old_value_keeps_its_own(cfg_of):
    """The default fit became 4 restarts + screened on/off patterns: a checkpoint cached under the old default
    (one start, no patterns; its key omitted those fields) must not serve a config at the new default, and the
    old fit spelt out keeps the key it always had."""
    from gpbal.pipeline.checkpoint import KEYED_FIT_DEFAULTS

    key = lambda *o: cache_key(cfg_of("evaluate", ["controller=gpmpc", *o]))  # noqa: E731
    old = key("gp.fit.restarts=1", "gp.fit.mode_starts=false", "gp.fit.screen_n=null")
    assert key() != old
    with_keyed = {f"gp.fit.{k}={'null' if v is None else str(v).lower()}" for k, v in KEYED_FIT_DEFAULTS.items()}
    assert key(*sorted(with_keyed)) == old


def test_root_seed_reaches_the_runs_and_is_recorded(cfg_of, tmp_path):
    a = run_evaluate(cfg_of("evaluate", [*SMALL, "seed=0"]), str(tmp_path / "a"))
    b = run_evaluate(cfg_of("evaluate", [*SMALL, "seed=1"]), str(tmp_path / "b"))
    same = run_evaluate(cfg_of("evaluate", [*SMALL, "seed=5", "eval.seeds=[1]"]), str(tmp_path / "c"))
    assert a["seeds"] == {"root": 0, "data": 0, "split": 0, "fit": 0, "eval": [0]}
    from gpbal.provenance import code_commit

    assert a["code"]["commit"] == code_commit() != "" and a["code"]["utc"].endswith("Z")  # what produced it
    assert b["seeds"]["eval"] == [1] and b["per_run"]["seed"] == [1, 1]
    assert a["per_run"]["rmse_theta_deg"] != b["per_run"]["rmse_theta_deg"]
    assert same["per_run"]["rmse_theta_deg"] == b["per_run"]["rmse_theta_deg"]  # eval.seeds overrides


def test_cache_key_hashes_a_mismatch_preset_by_its_values(cfg_of, monkeypatch):
    """A re-calibrated preset (same name, new values) must not reuse the GPs trained on the old plant."""
    from gpbal.robots import robot_definition

    key = lambda *o: cache_key(cfg_of("evaluate", ["controller=gpmpc", *o]))  # noqa: E731
    nominal, twin = key(), key("robot.mismatch=paper_rig")
    presets = robot_definition("furuta").mismatch
    monkeypatch.setitem(presets, "paper_rig", {**presets["paper_rig"], "stiction": 0.05})
    assert key("robot.mismatch=paper_rig") not in (twin, nominal)
    assert key() == nominal  # the nominal plant's key has no preset values in it: unchanged


def test_the_twins_random_effects_follow_the_runs_seed_unless_the_plant_sets_it(cfg_of, tmp_path):
    """Two batches on other eval.seeds are other realisations of the twin's disturbances (as of its sensor noise);
    robot.plant.seed still pins the rig's stream."""
    twin = [*SMALL, "robot.mismatch=paper_rig", "eval.seeds=[3]"]
    follows = run_evaluate(cfg_of("evaluate", twin), str(tmp_path / "a"))
    spelt = run_evaluate(cfg_of("evaluate", [*twin, "+robot.plant.seed=3"]), str(tmp_path / "b"))
    pinned = run_evaluate(cfg_of("evaluate", [*twin, "+robot.plant.seed=0"]), str(tmp_path / "c"))
    assert follows["per_run"]["rmse_alpha_deg"] == spelt["per_run"]["rmse_alpha_deg"]
    assert follows["per_run"]["rmse_alpha_deg"] != pinned["per_run"]["rmse_alpha_deg"]
