"""Data collection: numerical differentiation, the open-loop Furuta pool, dataset persistence and splits."""

import math

import numpy as np
import pytest
import torch

from gpbal.data.collect import OpenLoopCollector
from gpbal.data.dataset import Dataset
from gpbal.data.derivatives import differentiate_midpoints, midpoint_stencil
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


def test_load_rejects_foreign_files(tmp_path):
    bad = tmp_path / "x.npz"
    np.savez(bad, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a gpbal dataset"):
        Dataset.load(str(bad))
    with pytest.raises(FileNotFoundError):
        Dataset.load(str(tmp_path / "missing.npz"))
