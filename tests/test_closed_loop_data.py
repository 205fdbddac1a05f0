"""Closed-loop training data (``data.closed_loop``): the samples are balanced and labelled as the open-loop pool
is, the refit keeps N with the stated split, bad settings fail before any work, and configs that do not use the
step keep their GP cache keys and stored run configs."""

import numpy as np
import pytest
import torch

from gpbal.config.schema import validate
from gpbal.config.seeds import resolve_seeds
from gpbal.control.eic import EICController
from gpbal.data.closed_loop import collect_closed_loop, label_loop, run_tapped_loop
from gpbal.data.collector_settings import OpenLoopSettings
from gpbal.data.derivatives import midpoint_stencil, stencil_noise_std
from gpbal.pipeline.checkpoint import cache_key, checkpoint_config, fit_models
from gpbal.pipeline.common import build_robot, collect_or_load
from gpbal.pipeline.resume import run_config
from gpbal.robots.furuta import Furuta
from gpbal.sim.initial import initial_states
from gpbal.sim.sensors import Sensor
from gpbal.trajectories import CompositeSine

NOISE = 0.003068  # fig10a's position noise: 2 counts of the 4096-count encoders


@pytest.fixture(scope="module")
def eic_loops():
    """The same two EIC runs (1.5 s, Fig. 10's reference) labelled through an exact sensor and through fig10a's."""
    torch.set_default_dtype(torch.float64)
    robot, traj = Furuta(), CompositeSine(a1=0.6, w1=1.0, a2=0.4, w2=4.0)
    s0, _ = initial_states(robot, traj, None, 2, [1000])
    out = {}
    for name, data, w in (("exact", OpenLoopSettings(quantize=False), None),
                          ("noisy", OpenLoopSettings(position_noise_std=(NOISE, NOISE)), None),
                          ("exact_w10", OpenLoopSettings(quantize=False), 10),
                          ("noisy_w10", OpenLoopSettings(position_noise_std=(NOISE, NOISE)), 10)):
        out[name] = collect_closed_loop(robot, EICController(), traj, s0, 1.5, 0.02, 0.001, Sensor(1, 1), data,
                                        seed=1000, segment_offset=500, progress=False, half_width=w)
    return robot, out


def _plant_labels(robot, ds):
    """The plant's theta2_dot and kappa_alpha at each sample's (estimated) inputs and applied input."""
    x = torch.tensor(ds.x)
    u = torch.tensor(ds.y_alpha) + x[:, 4:5]  # y_alpha = u_d - alpha2_dot
    return (robot.plant.f_theta(x[:, :4], u).numpy()[:, 0],
            robot.plant.kappa_alpha(x[:, :4], x[:, 4:5], x[:, 5:]).numpy()[:, 0])


def test_closed_loop_samples_are_balanced_and_labelled_as_the_pool_is(eic_loops):
    robot, loops = eic_loops
    exact, noisy = loops["exact"], loops["noisy"]
    # 2 runs x 1.5 s at the pool's 100 Hz, minus the 6-sample stencil; none fell; segments kept apart
    assert len(exact) == len(noisy) == 2 * (150 - 5)
    assert exact.meta["runs_fallen"] == 0 and set(np.unique(exact.segment)) == {500, 501}
    assert exact.x_names == robot.spec.z_names and exact.y_theta_names == ["theta_ddot"]  # the pool's columns
    # balanced: |alpha| stays near upright (the falling swings run out to pi/3 = 1.05 rad)
    assert np.abs(noisy.columns(["alpha"])).max() < 0.2
    # exact positions: the labels are the plant's (u_k paired with its ZOH interval; a shift by one log sample
    # puts kappa_alpha off by ~30 % of its spread)
    theta, kappa = _plant_labels(robot, exact)
    assert np.sqrt(np.mean((kappa - exact.y_alpha[:, 0]) ** 2)) < 0.02 * exact.y_alpha.std()
    # fig10a's sensor: the label noise is the position noise through the stencil, sqrt(s^2 + q^2/12) ||C_2||
    q = float(robot.angle_resolution[0])
    level = np.sqrt(NOISE**2 + q**2 / 12) * np.linalg.norm(midpoint_stencil(0.01, 3)[2])
    noise = noisy.y_theta[:, 0] - exact.y_theta[:, 0]
    assert 0.8 < np.sqrt(np.mean(noise**2)) / level < 1.25
    theta, _ = _plant_labels(robot, noisy)
    assert np.sqrt(np.mean((theta - noisy.y_theta[:, 0]) ** 2)) < 1.6 * level


def test_a_longer_closed_loop_stencil_trades_noise_for_a_small_smoothing(eic_loops):
    robot, loops = eic_loops
    exact, noisy = loops["exact_w10"], loops["noisy_w10"]
    assert len(exact) == 2 * (150 - 19) and exact.meta["diff_half_width"] == 10  # 20 samples a stencil
    assert loops["exact"].meta["diff_half_width"] == 3  # None: the pool's
    q = float(robot.angle_resolution[0])
    level3, level10 = (stencil_noise_std(0.01, w, noise_std=np.sqrt(NOISE**2 + q**2 / 12))[2] for w in (3, 10))
    assert level10 < level3 / 15  # 0.47 against 10.2 rad/s^2
    # the label noise falls as the stencil says, and the label's error on exact positions (the smoothing of the
    # loop's ZOH accelerations) grows by little: 1.58 -> 1.64 rad/s^2 over 3 s of this loop, noise 9.8 -> 0.44
    noise = noisy.y_theta[:, 0] - exact.y_theta[:, 0]
    assert 0.7 < np.sqrt(np.mean(noise**2)) / level10 < 1.4
    rms = lambda ds: np.sqrt(np.mean((_plant_labels(robot, ds)[0] - ds.y_theta[:, 0]) ** 2))  # noqa: E731
    assert rms(exact) < 1.15 * rms(loops["exact"]) < 0.25 * level3


def test_one_tapped_loop_labelled_twice_is_two_collections(eic_loops):
    robot, loops = eic_loops  # the diagnostic (gpbal.analysis.stencil_pairs) runs a loop once and labels it per stencil
    traj = CompositeSine(a1=0.6, w1=1.0, a2=0.4, w2=4.0)
    s0, _ = initial_states(robot, traj, None, 2, [1000])
    loop = run_tapped_loop(robot, EICController(), traj, s0, 1.5, 0.02, 0.001, Sensor(1, 1), 0.01, progress=False)
    for name, w in (("noisy", None), ("noisy_w10", 10)):
        ds = label_loop(robot, loop, OpenLoopSettings(position_noise_std=(NOISE, NOISE)), seed=1000,
                        segment_offset=500, half_width=w)
        ref = loops[name]
        for a, b in ((ds.x, ref.x), (ds.y_alpha, ref.y_alpha), (ds.y_theta, ref.y_theta), (ds.segment, ref.segment)):
            assert np.array_equal(a, b)
        assert ds.meta == ref.meta


def test_stencil_noise_std_is_the_monte_carlo_std_of_differentiated_noise():
    rng = np.random.default_rng(0)
    q = rng.normal(0.0, 0.002, size=(200_000, 1))
    from gpbal.data.derivatives import differentiate_midpoints

    measured = differentiate_midpoints(q, 0.01, 4)[:, :, 0].std(axis=0)
    np.testing.assert_allclose(measured, stencil_noise_std(0.01, 4, noise_std=0.002), rtol=0.01)


SMALL = ["robot=furuta", "controller=gpmpc", "trajectory=composite_sine", "data.collector.n_swings=20",
         "data.n_train=40", "data.n_test=20", "gp.fit.lbfgs_max_iter=3", "gp.fit.progress_bar=false",
         "eval.progress=false", "logger=none"]


def test_refit_has_n_points_with_the_stated_split(cfg_of):
    cfg = cfg_of("evaluate", SMALL + ["data.closed_loop.fraction=0.25", "data.closed_loop.n_runs=2",
                                      "data.closed_loop.duration=0.3", "data.closed_loop.diff_half_width=5"])
    resolve_seeds(cfg)
    validate(cfg)
    robot = build_robot(cfg)
    ds = collect_or_load(cfg, robot, None, progress=False)
    gps, metrics = fit_models(cfg, robot, ds)
    cl = metrics["closed_loop"]
    assert (cl["n_open"], cl["n_closed"]) == (30, 10) and metrics["split"]["n_train"] == 40
    for gp in gps.values():
        assert gp.train_x.shape[0] == 40
    # the first 30 are the draw's first 30 open-loop points (the nested split), in the GPs' input columns
    inputs = metrics["split"]["inputs"]
    open_part = ds.split(30, 20, seed=int(cfg.data.split_seed))[0].columns(inputs)
    x = gps["gp_theta"].train_x.numpy()
    np.testing.assert_array_equal(x[:30], open_part)
    # the other 10 are from the closed loop: balanced, and none is a pool sample
    alpha = x[30:, inputs.index("alpha")]
    assert np.abs(alpha).max() < 0.3 and cl["alpha_abs_max"] == pytest.approx(np.abs(alpha).max())
    pool = ds.columns(inputs)
    assert not any((pool == row).all(1).any() for row in x[30:])
    assert cl["first_fit"]["gp_theta"]["heldout"] and cl["runs_fallen"] == 0



def test_refit_on_the_first_fits_hypers_only_conditions_on_the_union(cfg_of):
    loop = ["data.closed_loop.fraction=0.25", "data.closed_loop.n_runs=2", "data.closed_loop.duration=0.3",
            "data.closed_loop.diff_half_width=5"]
    one_start = ["gp.fit.restarts=1", "gp.fit.mode_starts=false", "gp.fit.screen_n=null"]  # the mechanism, faster
    fitted = {}
    pool = ["data.closed_loop.noise=pool"]  # every sample at the first fit's noise level
    for name, extra in (("first", ["data.n_train=30"]), ("union", loop + pool),  # hypers=first: the default
                        ("refit", loop + pool + ["data.closed_loop.hypers=refit"]),
                        ("own_noise", loop)):  # noise=fit: the default
        cfg = cfg_of("evaluate", SMALL + one_start + extra)
        resolve_seeds(cfg)
        validate(cfg)
        robot = build_robot(cfg)
        fitted[name] = fit_models(cfg, robot, collect_or_load(cfg, robot, None, progress=False))
    for gp_name in ("gp_alpha", "gp_theta"):
        first, union = (fitted[k][1][gp_name]["kernel"] for k in ("first", "union"))
        for label, kernel in first.items():  # raw units: the open-loop fit's hyper-parameters, unchanged
            for key in ("outputscale", "noise"):
                assert union[label][key] == pytest.approx(kernel[key], rel=1e-9)
            assert union[label]["lengthscale"] == pytest.approx(kernel["lengthscale"], rel=1e-9)
        assert fitted["union"][0][gp_name].train_x.shape[0] == 40  # but conditioned on all 40 points
        assert fitted["refit"][1][gp_name]["kernel"] != first  # hypers=refit fits on the union
        # noise=fit: the same kernel and pool noise, and the 10 closed-loop samples at their own level
        own, groups = fitted["own_noise"][0][gp_name], fitted["own_noise"][1][gp_name]["noise_groups"]
        assert fitted["own_noise"][1][gp_name]["kernel"] == union and fitted["union"][0][gp_name].noise_scale is None
        assert (own.noise_scale[:, :30] == 1).all() and (own.noise_scale[:, 30:] == groups[0]["factor"]).all()
        assert groups[0]["log_lik_gain"] >= 0 and groups[0]["group_noise_std"] < groups[0]["noise_std"]

@pytest.mark.parametrize("overrides, message", [
    (["data.closed_loop.fraction=1.0"], "data.closed_loop.fraction must be in [0, 1), got 1.0"),
    (["data.closed_loop.fraction=-0.1"], "data.closed_loop.fraction must be in [0, 1), got -0.1"),
    (["data.closed_loop.fraction=0.5", "data.closed_loop.n_runs=0"], "data.closed_loop.n_runs must be"),
    (["data.closed_loop.fraction=0.5", "eval.seeds=[1000]"], "data.closed_loop.seed=1000 is one of eval.seeds"),
    (["data.closed_loop.fraction=0.9"], "leaves 4 open-loop points"),
    (["data.closed_loop.fraction=0.5", "data.n_train=400", "data.closed_loop.n_runs=1",
      "data.closed_loop.duration=1.0"], "200 closed-loop points wanted"),
    (["data.closed_loop.fraction=0.5", "data.closed_loop.diff_half_width=1"],
     "data.closed_loop.diff_half_width must be null (the pool's) or an integer >= 2"),
    (["data.closed_loop.fraction=0.5", "data.closed_loop.hypers=fixed"],
     "data.closed_loop.hypers must be one of ['refit', 'first'], got 'fixed'"),
    (["data.closed_loop.fraction=0.5", "data.closed_loop.pairs=smoothed"],
     "data.closed_loop.pairs must be one of ['value', 'filtered'], got 'smoothed'"),
    (["data.closed_loop.fraction=0.5", "data.closed_loop.noise=own"],
     "data.closed_loop.noise must be one of ['pool', 'fit'], got 'own'"),
    (["data.closed_loop.fraction=0.5", "data.closed_loop.noise=fit", "data.closed_loop.hypers=refit"],
     "it needs data.closed_loop.hypers=first, got 'refit'"),
])
def test_bad_closed_loop_settings_fail_at_validation(cfg_of, overrides, message):
    cfg = cfg_of("evaluate", SMALL + overrides)
    resolve_seeds(cfg)
    with pytest.raises(ValueError) as err:
        validate(cfg)
    assert message in str(err.value)


def test_a_train_config_has_no_controller_for_the_closed_loop(cfg_of):
    cfg = cfg_of("train", ["data.closed_loop.fraction=0.5"])
    resolve_seeds(cfg)
    with pytest.raises(ValueError, match="needs a GP-MPC controller"):
        validate(cfg)


#: GP cache keys of configs without closed-loop data, as computed before the step existed (4305c8a), with the
#: fit of that time spelt out (the default fit changed after it; the old fit keeps its keys)
_OLD_FIT = ["gp.fit.mode_starts=false", "gp.fit.screen_n=null"]
KEYS = [("evaluate", ["experiment=fig10a", "data.n_train=400", "data.split_seed=1", *_OLD_FIT], "38dac6ff11f6c4c1"),
        ("evaluate", ["experiment=fig10a", "gp.hypers=fixed", "data.n_train=100", *_OLD_FIT], "d1429d93a399d33e"),
        ("evaluate", ["robot=bikebot", "controller=gpmpc", "gp.fit.restarts=1", *_OLD_FIT], "bc19e4eee5c0065d"),
        ("train", ["gp.fit.restarts=1", *_OLD_FIT], "8102a4a465c7ca75"),
        ("train", ["robot=cartpole", "gp.fit.restarts=1", *_OLD_FIT], "dbe55db391134d49")]


@pytest.mark.parametrize("name, overrides, key", KEYS)
def test_configs_without_closed_loop_data_keep_their_cache_keys(cfg_of, name, overrides, key):
    for extra in ([], ["data.closed_loop.fraction=0"]):  # unset or set to off: the same key, no record
        cfg = cfg_of(name, overrides + extra)
        resolve_seeds(cfg)
        validate(cfg)
        assert cache_key(cfg) == key
        assert "closed_loop" not in checkpoint_config(cfg)["data"] and "closed_loop" not in run_config(cfg)["data"]


def test_closed_loop_data_get_their_own_key_recording_the_loop(cfg_of):
    base = ["experiment=fig10a", "data.n_train=400", "data.split_seed=1"]
    keys, records = set(), []
    for extra in ([], ["data.closed_loop.fraction=0.5"], ["data.closed_loop.fraction=0.5", "controller.mpc.nu=2"],
                  ["data.closed_loop.fraction=0.5", "trajectory.a1=0.3"]):
        cfg = cfg_of("evaluate", base + extra)
        resolve_seeds(cfg)
        validate(cfg)
        keys.add(cache_key(cfg))
        records.append(checkpoint_config(cfg)["data"].get("closed_loop"))
    assert len(keys) == 4  # the loop's controller and reference shape the GPs: neither may share a checkpoint
    assert records[0] is None and records[1]["fraction"] == 0.5 and records[1]["seed"] == 1000
    assert records[2]["controller"]["mpc"]["nu"] == 2 and records[3]["trajectory"]["a1"] == 0.3
    assert "execution" not in records[1]["controller"]["mpc"]  # speed only


def test_the_closed_loop_stencil_is_keyed_when_set_and_unset_keeps_the_key_it_had(cfg_of):
    base = ["experiment=fig10a", "data.n_train=400", "data.split_seed=1", "data.closed_loop.fraction=0.5"]
    before = {"diff_half_width": "null", "hypers": "refit", "pairs": "value", "noise": "pool"}  # the first form
    today = {"diff_half_width": 20, "hypers": "first", "pairs": "filtered", "noise": "fit"}  # the defaults

    def key_and_record(fields: dict):
        cfg = cfg_of("evaluate", base + [f"data.closed_loop.{k}={v}" for k, v in fields.items()])
        resolve_seeds(cfg)
        validate(cfg)
        return cache_key(cfg), checkpoint_config(cfg)["data"]["closed_loop"]

    key, record = key_and_record(before)
    assert key == "d26c419c1134a664"  # the key the step had before the four fields existed
    assert not set(before) & set(record)
    keys = {key}
    for field, value in today.items():  # each field is keyed, alone, against the first form
        if field == "noise":  # noise=fit needs hypers=first
            k, r = key_and_record({**before, "hypers": "first", field: value})
        else:
            k, r = key_and_record({**before, field: value})
        assert r[field] == value and k not in keys
        keys.add(k)
    assert key_and_record({}) == key_and_record(today)  # the defaults, unset or spelt out


@pytest.mark.parametrize("data, arm", [
    ({"closed_loop_fraction": 0.5}, "closed-loop data 0.5"),
    ({"closed_loop_fraction": 0.5, "closed_loop_diff_half_width": 10, "closed_loop_hypers": "first"},
     "closed-loop data 0.5 (diff_half_width=10, hypers=first)"),
    ({"closed_loop_fraction": 0.5, "closed_loop_diff_half_width": 20, "closed_loop_hypers": "first",
      "closed_loop_pairs": "filtered"}, "closed-loop data 0.5 (diff_half_width=20, hypers=first, pairs=filtered)"),
    ({}, "")])
def test_a_closed_loop_variant_is_an_arm_of_its_own(tmp_path, data, arm):
    from gpbal.analysis.sweep import load_point

    res = {"_dir": ".", "per_run": {"failed": [False], "e_ss": [0.1]},
           "controller_info": {"n_train": 100, "data": {"split_seed": 0, **data}}}
    assert load_point(str(tmp_path), res).arm == arm
