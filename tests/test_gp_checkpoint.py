"""Checkpoint round trip and clean failures on missing, corrupt, foreign or mismatched files."""

from __future__ import annotations

import os
import struct
import zipfile

import numpy as np
import pytest
import torch

import gpbal
from gpbal.gp import (
    GPFitSettings,
    TrainedGP,
    data_hash,
    fit_gp,
    load_gp,
    load_gp_checkpoint,
    save_gp_checkpoint,
)
from gpbal.gp.checkpoint import _digest

D64 = torch.float64




@pytest.fixture(scope="module")
def gps() -> dict[str, TrainedGP]:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(60, 4, generator=g, dtype=D64)
    y_alpha = torch.sin(x[:, :1] + x[:, 1:2]) + 0.01 * torch.randn(60, 1, generator=g, dtype=D64)
    y_theta = torch.cat([x[:, 2:3] ** 2, torch.cos(x[:, 3:4])], dim=1)
    settings = GPFitSettings(lbfgs_max_iter=3, progress_bar=False)
    names = ["theta", "alpha", "alpha_dot", "alpha_ddot"]
    return {
        "gp_alpha": fit_gp(x, y_alpha, names, ["kappa_alpha"], settings, name="gp_alpha"),
        "gp_theta": TrainedGP.from_hyperparameters(
            x, y_theta, names, ["X_ddot", "Y_ddot"], torch.ones(2, 4, dtype=D64), torch.ones(2, dtype=D64),
            torch.full((2,), 1e-2, dtype=D64), name="gp_theta",
        ),
    }  # fmt: skip


@pytest.fixture()
def ckpt(tmp_path, gps) -> str:
    path = str(tmp_path / "sub" / "gp.pt")
    save_gp_checkpoint(
        path, gps, robot="furuta", config={"gp": {"n_train": 60, "inputs": ["a"]}}, data_hash="abc"
    )
    return path


def test_round_trip_predicts_identically(ckpt, gps) -> None:
    loaded = load_gp(ckpt, robot="furuta")
    assert set(loaded) == {"gp_alpha", "gp_theta"}
    xq = torch.randn(33, 4, dtype=D64)
    for key, gp in gps.items():
        new = loaded[key]
        for a, b in zip(gp.predict(xq, include_noise=True), new.predict(xq, include_noise=True), strict=True):
            assert torch.equal(a, b)
        for a, b in zip(
            gp.predictor().predict_with_jacobian(xq), new.predictor().predict_with_jacobian(xq), strict=True
        ):
            assert torch.equal(a, b)
        for a, b in zip(gp.predict_gpytorch(xq), new.predict_gpytorch(xq), strict=True):
            assert torch.equal(a, b)
        assert new.kernel_params() == gp.kernel_params()
        assert (new.input_names, new.output_names, new.name) == (gp.input_names, gp.output_names, gp.name)
        assert new.mll_history == gp.mll_history and new.fit_seconds == gp.fit_seconds
        assert torch.equal(new.train_x, gp.train_x) and torch.equal(new.train_y, gp.train_y)


def test_file_is_weights_only_with_metadata(ckpt) -> None:
    payload = torch.load(ckpt, weights_only=True)
    assert payload["format"] == "gpbal.gp_checkpoint" and payload["format_version"] == 1
    assert payload["gpbal_version"] == gpbal.__version__
    assert payload["robot"] == "furuta" and payload["data_hash"] == "abc"
    assert payload["config"] == {"gp": {"n_train": 60, "inputs": ["a"]}}
    assert payload["gps"]["gp_alpha"]["settings"]["optimizer"] == "lbfgs"
    assert os.listdir(os.path.dirname(ckpt)) == ["gp.pt"]  # no temporary file left behind


def test_missing_file(tmp_path) -> None:
    path = str(tmp_path / "nope.pt")
    with pytest.raises(FileNotFoundError, match=f"GP checkpoint not found: {path}"):
        load_gp_checkpoint(path)


def test_truncated_file(ckpt) -> None:
    data = open(ckpt, "rb").read()
    with open(ckpt, "wb") as fh:
        fh.write(data[: len(data) // 2])
    with pytest.raises(ValueError, match=rf"{ckpt} is not a readable torch file \(truncated"):
        load_gp_checkpoint(ckpt)


def test_corrupt_and_non_torch_files(tmp_path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    text = tmp_path / "notes.txt"
    text.write_text("hello, not a checkpoint\n")
    for path in (junk, text):
        with pytest.raises(ValueError, match=rf"{path} is not a readable torch file"):
            load_gp_checkpoint(str(path))


def test_flipped_byte_in_tensor_data_is_detected(ckpt) -> None:
    with zipfile.ZipFile(ckpt) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    data = bytearray(open(ckpt, "rb").read())
    # Local header is 30 bytes + name + extra field; flip one byte in the middle of the largest tensor.
    with open(ckpt, "rb") as fh:
        fh.seek(info.header_offset + 26)
        name_len, extra_len = struct.unpack("<HH", fh.read(4))
    data[info.header_offset + 30 + name_len + extra_len + info.file_size // 2] ^= 0x10
    with open(ckpt, "wb") as fh:
        fh.write(bytes(data))
    with pytest.raises(ValueError, match=rf"{ckpt}: GP checkpoint is corrupt"):
        load_gp_checkpoint(ckpt)


def test_other_zip_archive(tmp_path) -> None:
    npz = tmp_path / "dataset.npz"
    np.savez(npz, x=np.ones(3))
    with pytest.raises(ValueError, match=rf"{npz} is not a readable torch file"):
        load_gp_checkpoint(str(npz))


def test_foreign_torch_files(tmp_path) -> None:
    tensors = tmp_path / "weights.pt"
    torch.save({"layer.weight": torch.zeros(2)}, tensors)
    with pytest.raises(
        ValueError, match=rf"{tensors} is a torch file but not a gpbal GP checkpoint \(format tag None"
    ):
        load_gp_checkpoint(str(tensors))
    module = tmp_path / "module.pt"
    torch.save(torch.nn.Linear(2, 2), module)  # a pickled object: refused by weights_only
    with pytest.raises(ValueError, match=rf"{module} is not a gpbal GP checkpoint: it holds objects"):
        load_gp_checkpoint(str(module))
    bare = tmp_path / "tensor.pt"
    torch.save(torch.ones(3), bare)
    with pytest.raises(ValueError, match="format tag 'Tensor'"):
        load_gp_checkpoint(str(bare))


def test_wrong_version_and_incomplete(tmp_path, ckpt) -> None:
    payload = torch.load(ckpt, weights_only=True)
    payload["format_version"] = 99
    torch.save(payload, tmp_path / "v99.pt")
    with pytest.raises(ValueError, match="format version 99 is not supported"):
        load_gp_checkpoint(str(tmp_path / "v99.pt"))
    payload["format_version"] = 1
    del payload["gps"]["gp_alpha"]["train_x"]
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(ValueError, match="corrupt \\(checksum mismatch"):
        load_gp_checkpoint(str(tmp_path / "edited.pt"))
    payload["checksum"] = _digest({k: payload[k] for k in ("robot", "config", "data_hash", "gps")})
    torch.save(payload, tmp_path / "broken.pt")
    with pytest.raises(ValueError, match="GP entry 'gp_alpha' cannot be rebuilt.*train_x"):
        load_gp_checkpoint(str(tmp_path / "broken.pt"))


def test_robot_mismatch_and_missing_gp(ckpt, tmp_path, gps) -> None:
    with pytest.raises(ValueError, match=rf"{ckpt}: GP checkpoint is for robot 'furuta', expected 'bikebot'"):
        load_gp(ckpt, robot="bikebot")
    only = str(tmp_path / "alpha_only.pt")
    save_gp_checkpoint(only, {"gp_alpha": gps["gp_alpha"]}, "furuta", {}, "h")
    assert set(load_gp_checkpoint(only)) == {"gp_alpha"}
    with pytest.raises(ValueError, match=r"lacks \['gp_theta'\]"):
        load_gp(only)


def test_save_rejects_non_plain_config(tmp_path, gps) -> None:
    path = tmp_path / "c.pt"
    with pytest.raises(ValueError, match=r"config\.gp\.obj is a object"):
        save_gp_checkpoint(str(path), gps, "furuta", {"gp": {"obj": object()}}, "h")
    with pytest.raises(ValueError, match="robot must be a non-empty string"):
        save_gp_checkpoint(str(path), gps, "", {}, "h")
    assert not path.exists() and os.listdir(tmp_path) == []


def test_data_hash() -> None:
    a = np.arange(6, dtype=np.float64)
    h = data_hash(a, a * 2)
    assert h == data_hash(a.copy(), a * 2) == data_hash(torch.from_numpy(a), torch.from_numpy(a * 2))
    assert len(h) == 64
    assert h != data_hash(a.reshape(2, 3), a * 2)  # same bytes, other shape
    assert h != data_hash(a * 2, a)
    b = a.copy()
    b[0] = 1e-300
    assert h != data_hash(b, a * 2)
