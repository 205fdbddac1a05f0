"""Per-GP input columns (``robot.gp_alpha_inputs`` / ``robot.gp_theta_inputs``): each GP is fitted, checkpointed
and queried on its own columns of z, unset fields keep every cache key, and bad columns fail before any work."""

import pytest
import torch

from gpbal.config.schema import validate
from gpbal.config.seeds import resolve_seeds
from gpbal.control.models import GPControlModel
from gpbal.data.collect import OpenLoopCollector
from gpbal.gp import GPFitSettings
from gpbal.pipeline.checkpoint import cache_key
from gpbal.pipeline.common import build_robot, gp_input_columns
from gpbal.pipeline.precheck import check_buildable
from gpbal.robots.furuta import Furuta
from gpbal.training import fit_control_gps, save_control_gps

ONE = GPFitSettings(restarts=1, mode_starts=False, screen_n=None, lbfgs_max_iter=5, progress_bar=False)
OFF = ["alpha", "alpha_ddot"]  # gp_theta without theta_dot / alpha_dot


@pytest.fixture(scope="module")
def pool():
    torch.set_default_dtype(torch.float64)
    return OpenLoopCollector(n_swings=40).collect(Furuta(), seed=0, progress=False)


def test_each_gp_is_fitted_checkpointed_and_queried_on_its_own_columns(pool, tmp_path):
    robot = Furuta()
    gps, metrics = fit_control_gps(robot, pool, 120, 60, 0, {"gp_theta": OFF}, None, ONE)
    assert gps["gp_alpha"].input_names == list(robot.gp_inputs) and gps["gp_theta"].input_names == OFF
    assert metrics["split"]["inputs_by_gp"] == {"gp_alpha": list(robot.gp_inputs), "gp_theta": OFF}
    assert set(metrics["gp_theta"]["modes"]["theta_ddot"]) == set(OFF)

    path = str(tmp_path / "gp.ckpt")
    save_control_gps(path, gps, robot)
    model = GPControlModel.from_checkpoint(path, robot, variance="exact", mean="exact")
    z = torch.as_tensor(pool.x[:50])
    cols = [pool.x_names.index(c) for c in OFF]
    want = gps["gp_theta"].predict(z[:, cols])[0]
    torch.testing.assert_close(model.theta_accel_mean(z), want, rtol=1e-10, atol=1e-10)
    # the model reads gp_theta's columns only: moving theta_dot / alpha_dot leaves theta_ddot where it was
    moved = z.clone()
    moved[:, [pool.x_names.index("theta_dot"), pool.x_names.index("alpha_dot")]] += 3.0
    torch.testing.assert_close(model.theta_accel_mean(moved), want, rtol=1e-10, atol=1e-10)


def test_unknown_gp_in_the_columns_fails_naming_it(pool):
    with pytest.raises(ValueError, match=r"unknown GP\(s\) \['gp_beta'\]"):
        fit_control_gps(Furuta(), pool, 60, 30, 0, {"gp_beta": OFF}, None, ONE)


def test_per_gp_columns_from_the_config(cfg_of):
    assert gp_input_columns(cfg_of("evaluate", ["controller=gpmpc"])) is None
    shared = ["robot.gp_inputs=[alpha,alpha_dot,alpha_ddot]"]
    assert gp_input_columns(cfg_of("evaluate", shared)) == ["alpha", "alpha_dot", "alpha_ddot"]
    assert gp_input_columns(cfg_of("evaluate", [*shared, "robot.gp_theta_inputs=[alpha,alpha_ddot]"])) == \
        {"gp_alpha": ["alpha", "alpha_dot", "alpha_ddot"], "gp_theta": OFF}


def test_unset_or_shared_columns_keep_the_cache_key_and_own_columns_change_it(cfg_of):
    def key(*overrides):
        cfg = cfg_of("evaluate", ["experiment=fig10a", "data.n_train=400", *overrides])
        resolve_seeds(cfg)
        validate(cfg)
        build_robot(cfg)  # as the pipeline does: a null robot.gp_inputs becomes the robot's own
        return cache_key(cfg)

    base = key()
    shared = "[theta_dot,alpha,alpha_dot,alpha_ddot]"
    assert key("robot.gp_inputs=" + shared) == base  # the robot's own columns spelt out
    assert key("robot.gp_inputs=" + shared, "robot.gp_theta_inputs=" + shared) == base
    assert len({base, key("robot.gp_theta_inputs=[alpha,alpha_ddot]"),
                key("robot.gp_alpha_inputs=[alpha,alpha_ddot]")}) == 3


@pytest.mark.parametrize("override, message", [
    ("robot.gp_theta_inputs=[alpha,bogus]", r"robot.gp_theta_inputs names unknown column\(s\) \['bogus'\]"),
    ("robot.gp_alpha_inputs=[]", r"robot.gp_alpha_inputs=\[\] leaves the GP without inputs"),
])
def test_bad_per_gp_columns_fail_before_any_work(cfg_of, override, message):
    cfg = cfg_of("evaluate", ["controller=gpmpc", override])
    with pytest.raises(ValueError, match=message):
        check_buildable(cfg)
