"""Data collection: numerical differentiation, the open-loop Furuta pool, dataset persistence and splits, the
bikebot's dithered tracking trials."""

import math

import numpy as np
import pytest
import torch

from gpbal.control.base import Controller, ControlOutput
from gpbal.control.open_loop import DitheredController, MultiSineExcitation
from gpbal.data.collect import OpenLoopCollector, TrackingTrialsCollector
from gpbal.data.dataset import Dataset
from gpbal.data.derivatives import differentiate_midpoints, filtered_midpoints, filtered_zoh, midpoint_stencil
from gpbal.robots.bikebot import Bikebot
from gpbal.robots.furuta import Furuta


def test_midpoint_stencil_exact_on_cubics():
    h = 0.01
    t = np.arange(40) * h
    q = (1 + 2 * t - 3 * t**2 + 5 * t**3)[:, None]
    d = differentiate_midpoints(q, h, half_width=3, degree=3)
    tm = t[2:-3] + h / 2  # midpoints between samples j+2 and j+3
    np.testing.assert_allclose(d[:, 0, 0], 1 + 2 * tm - 3 * tm**2 + 5 * tm**3, atol=1e-10)
    np.testing.assert_allclose(d[:, 1, 0], 2 - 6 * tm + 15 * tm**2, atol=1e-8)
    np.testing.assert_allclose(d[:, 2, 0], -6 + 30 * tm, atol=1e-6)
    with pytest.raises(ValueError):
        midpoint_stencil(h, half_width=2, degree=4)


def test_filtered_zoh_is_the_acceleration_label_of_a_held_input():
    # q'' = u with u held over each period: the acceleration label is exactly the kernel average of u
    h, rng = 0.01, np.random.default_rng(0)
    u = rng.normal(size=(200, 1))
    q, v = np.zeros((200, 1)), 0.0
    for k in range(199):
        q[k + 1] = q[k] + h * v + 0.5 * h**2 * u[k]
        v += h * u[k, 0]
    for w in (3, 10):
        np.testing.assert_allclose(filtered_zoh(u, h, w), differentiate_midpoints(q, h, w)[:, 2], atol=1e-10)
        assert np.abs(differentiate_midpoints(q, h, w)[:, 2] - u[w - 1 : 200 - w]).max() > 0.5  # not u at the midpoint


def test_filtered_pairs_keep_a_linear_relation_the_value_pairs_break():
    # theta'' = a alpha + b alpha'' + c alpha' (the Furuta's pendulum equation near upright, a = -46, b = 1.05)
    h, a, b, c = 0.01, -46.0, 1.05, 0.5
    t = np.arange(300) * h
    alpha = 0.1 * np.sin(3 * t) + 0.05 * np.sin(11 * t + 1)
    alpha_1 = -0.1 / 3 * np.cos(3 * t) - 0.05 / 11 * np.cos(11 * t + 1)  # antiderivatives
    alpha_2 = -0.1 / 9 * np.sin(3 * t) - 0.05 / 121 * np.sin(11 * t + 1)
    q = np.stack([a * alpha_2 + b * alpha + c * alpha_1, alpha], axis=1)
    for w, value_error in ((10, 0.2), (20, 0.6)):
        f, d = filtered_midpoints(q, h, w), differentiate_midpoints(q, h, w)
        np.testing.assert_array_equal(f[:, 2], d[:, 2])  # the label is the same
        residual = lambda p: p[:, 2, 0] - (a * p[:, 0, 1] + b * p[:, 2, 1] + c * p[:, 1, 1])  # noqa: E731
        assert np.abs(residual(f)).max() < 0.01  # the trapezoidal antiderivatives' O(h^2)
        assert np.abs(residual(d)).max() > value_error  # 0.21 / 0.65 rad/s^2: a (k * alpha - alpha(t_mid))


@pytest.fixture(scope="module")
def furuta_pool():
    torch.set_default_dtype(torch.float64)
    return OpenLoopCollector(n_swings=60).collect(Furuta(), seed=0, progress=False)


def test_open_loop_pool_is_falls_only(furuta_pool):
    ds = furuta_pool
    s = ds.summary()
    assert s["samples"] >= 800
    assert np.abs(ds.columns(["alpha"])).max() <= math.pi / 3
    assert ds.meta["swings_not_fallen"] == 0  # every swing fell: no stabilised motion in the data
    assert ds.meta["mean_swing_duration_s"] < 1.5


def test_labels_match_the_plant_despite_quantisation(furuta_pool):
    ds, plant = furuta_pool, Furuta().plant
    x = torch.tensor(ds.x)
    kappa = plant.kappa_alpha(x[:, :4], x[:, 4:5], x[:, 5:]).numpy()
    err = kappa[:, 0] - ds.y_alpha[:, 0]
    assert np.sqrt(np.mean(err**2)) < 0.05 * ds.y_alpha.std()


def test_dataset_roundtrip_and_split(tmp_path, furuta_pool):
    path = tmp_path / "d.npz"
    furuta_pool.save(str(path))
    ds = Dataset.load(str(path))
    np.testing.assert_array_equal(ds.x, furuta_pool.x)
    assert ds.x_names == furuta_pool.x_names and ds.meta == furuta_pool.meta
    train, test = ds.split(200, 100, seed=0)
    assert len(train) == 200 and len(test) == 100
    assert not set(train.segment) & set(test.segment)
    with pytest.raises(ValueError, match="data.n_train=100000"):
        ds.split(100000, 10, seed=0)
    with pytest.raises(KeyError, match="nope"):
        ds.columns(["nope"])


def test_split_is_nested_in_n_with_a_fixed_test_set(furuta_pool):
    """One split seed is one draw: the training set for N contains the one for every smaller N (a learning
    curve adds data, never swaps it), the test set does not move with N, and another seed is another draw."""
    def rows(ds):
        return {tuple(r) for r in np.round(ds.x, 12)}

    sets = [furuta_pool.split(n, 100, seed=3) for n in (50, 100, 400)]
    for (small, test_a), (big, test_b) in zip(sets, sets[1:], strict=False):
        assert rows(small) < rows(big)
        np.testing.assert_array_equal(test_a.x, test_b.x)
    other, _ = furuta_pool.split(100, 100, seed=4)
    assert rows(other) != rows(sets[1][0])


def test_load_rejects_foreign_files(tmp_path):
    bad = tmp_path / "x.npz"
    np.savez(bad, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a gpbal dataset"):
        Dataset.load(str(bad))
    with pytest.raises(FileNotFoundError):
        Dataset.load(str(tmp_path / "missing.npz"))


class _Constant(Controller):
    """Returns the same command every step: the dither's reference point."""

    def reset(self, robot, trajectory, y0, dt):
        self.B = y0.shape[0]

    def step(self, t, y):
        return ControlOutput(u=torch.tensor([[0.1, -0.2]]).repeat(self.B, 1), alpha_d=torch.zeros(self.B, 2))


def test_dither_adds_the_scaled_multisine_to_the_base_command():
    robot = Bikebot()
    phase = torch.tensor([0.0, 0.3, 1.0])
    exc = MultiSineExcitation([[0.0], [1.5, 0.8]], [[1.0], [3.0, 7.0]], gate=math.inf, phase=phase)
    ctrl = DitheredController(_Constant(), exc, scale=torch.tensor([0.0, 1.0, 0.5]))
    y = torch.zeros(3, robot.x_dim)
    ctrl.reset(robot, None, y, 0.01)
    t = 0.37
    u = ctrl.step(t, y).u
    dither = 1.5 * torch.sin(3.0 * (t + phase)) + 0.8 * torch.sin(7.0 * (t + phase))
    torch.testing.assert_close(u[:, 0], torch.full((3,), 0.1))
    torch.testing.assert_close(u[:, 1], -0.2 + torch.tensor([0.0, 1.0, 0.5]) * dither)
    with pytest.raises(ValueError, match="dither scale has shape"):
        DitheredController(_Constant(), exc, scale=torch.ones(2)).reset(robot, None, y, 0.01)


def test_tracking_trials_take_per_trial_settings_and_name_bad_ones():
    c = TrackingTrialsCollector(amplitudes=(0.2, 0.3), speed_amplitude=(0.3, 0.0), speed_period=5.0)
    torch.testing.assert_close(c._per_trial("speed_amplitude"), torch.tensor([0.3, 0.0], dtype=torch.float64))
    torch.testing.assert_close(c._per_trial("speed_period"), torch.tensor([5.0, 5.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="speed_amplitude has 3 entries"):
        TrackingTrialsCollector(amplitudes=(0.2, 0.3), speed_amplitude=(0.3, 0.0, 0.1))
    with pytest.raises(ValueError, match="dither_amplitudes and dither_frequencies go together"):
        TrackingTrialsCollector(amplitudes=(0.2, 0.3), dither_amplitudes=((0.0,), (1.0,)))
    with pytest.raises(ValueError, match="has 3 channels, bikebot has m=2"):
        TrackingTrialsCollector(amplitudes=(0.2, 0.3), dither_amplitudes=((0.0,), (1.0,), (1.0,)),
                                dither_frequencies=((1.0,), (1.0,), (1.0,)), duration=0.1).collect(Bikebot(), 0)


def test_dithered_bikebot_trials_excite_the_drive_without_falls():
    """Without the dither the EIC keeps |u_f| <= 0.83 m/s^2 on the sinusoids; the circle asks for up to 2.4."""
    kw = dict(amplitudes=(0.1, 0.3), duration=4.0, eic=dict(k0=0.5, k1=1.0, k_p=4.0, k_d=6.0, eps=0.25))
    plain = TrackingTrialsCollector(**kw).collect(Bikebot(), seed=0, progress=False)
    dithered = TrackingTrialsCollector(**kw, dither_amplitudes=((0.0,), (1.5, 0.8)),
                                       dither_frequencies=((1.0,), (3.0, 7.0))).collect(Bikebot(), 0, False)
    assert plain.meta["trials_fallen"] == 0 and dithered.meta["trials_fallen"] == 0
    u_f = lambda d: np.abs(d.columns(["v_dot"])).max()  # noqa: E731
    assert u_f(plain) < 1.0 and u_f(dithered) > 1.8
