"""Training data for the two GPs: D_alpha = {x_alpha, y_alpha}, D_theta = {x_theta, y_theta} (paper (15), (24)).

The paper uses the same input tuple for both GPs, x_alpha = x_theta = (theta, alpha, alpha2_dot, u_f), so a
:class:`Dataset` stores one input matrix ``x`` with named columns and the two targets:

- ``y_alpha = u_d - alpha2_dot`` (kappa_alpha, N x n),
- ``y_theta = theta2_dot`` (N x m).

Every sample also carries the id of the swing (Furuta) or trial (bikebot) it came from, so that held-out
sets can be drawn from *other* swings than the training points.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np

from gpbal.io import atomic_write


@dataclass
class Dataset:
    """Pool of samples with named columns.

    Attributes:
        robot: robot name the data was collected on.
        x: ``N x d`` inputs, columns named by ``x_names`` (theta1, theta2, alpha1, alpha2, alpha2_dot, u_f).
        y_alpha: ``N x n`` targets kappa_alpha = u_d - alpha2_dot.
        y_theta: ``N x m`` targets theta2_dot.
        segment: ``N`` integer id of the swing / trial each sample belongs to.
        t: ``N`` time of the sample within its segment (s).
        x_names, y_alpha_names, y_theta_names: column names.
        meta: free-form JSON-serialisable summary (collection settings, counts).
    """

    robot: str
    x: np.ndarray
    y_alpha: np.ndarray
    y_theta: np.ndarray
    segment: np.ndarray
    t: np.ndarray
    x_names: list[str]
    y_alpha_names: list[str]
    y_theta_names: list[str]
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.x.shape[0]
        if self.x.ndim != 2 or self.x.shape[1] != len(self.x_names):
            raise ValueError(f"x has shape {self.x.shape}, expected N x {len(self.x_names)} ({self.x_names})")
        for name, arr, width in (
            ("y_alpha", self.y_alpha, len(self.y_alpha_names)),
            ("y_theta", self.y_theta, len(self.y_theta_names)),
        ):
            if arr.shape != (n, width):
                raise ValueError(f"{name} has shape {arr.shape}, expected ({n}, {width})")
        if self.segment.shape != (n,) or self.t.shape != (n,):
            raise ValueError(f"segment/t must have shape ({n},), got {self.segment.shape}/{self.t.shape}")

    def __len__(self) -> int:
        return self.x.shape[0]

    @property
    def n_segments(self) -> int:
        return int(np.unique(self.segment).size)

    def columns(self, names: list[str]) -> np.ndarray:
        """Select input columns by name. Returns ``N x len(names)``; unknown names raise ``KeyError``."""
        missing = [c for c in names if c not in self.x_names]
        if missing:
            raise KeyError(f"unknown input column(s) {missing}; available: {self.x_names}")
        return self.x[:, [self.x_names.index(c) for c in names]]

    def subset(self, index: np.ndarray) -> Dataset:
        """Rows ``index`` (an integer or boolean array) as a new dataset."""
        return Dataset(
            robot=self.robot,
            x=self.x[index],
            y_alpha=self.y_alpha[index],
            y_theta=self.y_theta[index],
            segment=self.segment[index],
            t=self.t[index],
            x_names=list(self.x_names),
            y_alpha_names=list(self.y_alpha_names),
            y_theta_names=list(self.y_theta_names),
            meta=dict(self.meta),
        )

    def concat(self, other: Dataset) -> Dataset:
        """This dataset's rows followed by ``other``'s (same robot and columns); ``meta`` is this one's.

        Segment ids are kept as they are: give ``other`` ids apart from this one's where they must not merge."""
        if (other.robot, other.x_names, other.y_alpha_names, other.y_theta_names) != (
                self.robot, self.x_names, self.y_alpha_names, self.y_theta_names):
            raise ValueError(f"cannot concatenate {other.robot} data with columns {other.x_names} to {self.robot} "
                             f"data with columns {self.x_names}")
        return Dataset(
            robot=self.robot,
            x=np.concatenate([self.x, other.x]),
            y_alpha=np.concatenate([self.y_alpha, other.y_alpha]),
            y_theta=np.concatenate([self.y_theta, other.y_theta]),
            segment=np.concatenate([self.segment, other.segment]),
            t=np.concatenate([self.t, other.t]),
            x_names=list(self.x_names),
            y_alpha_names=list(self.y_alpha_names),
            y_theta_names=list(self.y_theta_names),
            meta=dict(self.meta),
        )

    def split(self, n_train: int, n_test: int, seed: int, test_fraction: float = 0.3,
              n_train_key: str = "data.n_train") -> tuple[Dataset, Dataset]:
        """Train/test split by segment: test points come from segments never used for training.

        Segments are shuffled with ``seed``; about ``test_fraction`` of them are held out. The ``n_test`` test
        points are drawn from the held-out segments, then the training points are the first ``n_train`` of one
        random order of the training segments' points. So for one ``seed`` the training sets are *nested* (the
        set for ``N`` contains the set for every smaller ``N``) and the test set is the same for every ``N``:
        a sweep over ``N`` at fixed ``seed`` is a learning curve, and ``seed`` indexes the draw.

        ``n_train_key`` is the config key named when the pool is too small (the reference GP's is
        ``gp.reference_n_train``).

        Raises:
            ValueError: if there are fewer than two segments or not enough points on either side.
        """
        rng = np.random.default_rng(seed)
        segs = np.unique(self.segment)
        if segs.size < 2:
            raise ValueError(f"need >= 2 segments for a held-out split, dataset has {segs.size}")
        rng.shuffle(segs)
        n_test_segs = max(1, int(round(test_fraction * segs.size)))
        test_mask = np.isin(self.segment, segs[:n_test_segs])
        train_idx, test_idx = np.flatnonzero(~test_mask), np.flatnonzero(test_mask)
        if train_idx.size < n_train:
            raise ValueError(
                f"{n_train_key}={n_train} but only {train_idx.size} samples in the training segments "
                f"(pool {len(self)} samples, {segs.size} segments): lower {n_train_key} or collect more "
                "swings/trials"
            )
        if test_idx.size < n_test:
            raise ValueError(f"n_test={n_test} but only {test_idx.size} held-out samples")
        test = rng.choice(test_idx, size=n_test, replace=False)
        train = rng.permutation(train_idx)[:n_train]
        return self.subset(np.sort(train)), self.subset(np.sort(test))

    def summary(self) -> dict:
        """JSON-friendly description: counts, segment durations and per-column ranges."""
        segs, counts = np.unique(self.segment, return_counts=True)
        durations = np.array([self.t[self.segment == s].max() - self.t[self.segment == s].min() for s in segs])
        ranges = {
            name: [float(col.min()), float(col.max())]
            for name, col in zip(
                self.x_names + self.y_alpha_names + self.y_theta_names,
                np.concatenate([self.x, self.y_alpha, self.y_theta], axis=1).T,
                strict=True,
            )
        } if len(self) else {}
        return {
            "robot": self.robot,
            "samples": len(self),
            "segments": int(segs.size),
            "mean_segment_duration_s": float(durations.mean()) if durations.size else 0.0,
            "max_segment_duration_s": float(durations.max()) if durations.size else 0.0,
            "samples_per_segment_mean": float(counts.mean()) if counts.size else 0.0,
            "ranges": ranges,
            **{k: v for k, v in self.meta.items() if isinstance(v, (int, float, str, bool))},
        }

    # ------------------------------------------------------------------ persistence
    def save(self, path: str) -> None:
        """Write an ``.npz`` atomically (temporary file + rename), so a crash never leaves a partial file."""
        arrays = dict(
            robot=np.array(self.robot), x=self.x, y_alpha=self.y_alpha, y_theta=self.y_theta, segment=self.segment,
            t=self.t, x_names=np.array(self.x_names), y_alpha_names=np.array(self.y_alpha_names),
            y_theta_names=np.array(self.y_theta_names), meta=np.array(json.dumps(self.meta)),
        )
        atomic_write(path, lambda fh: np.savez(fh, **arrays))

    @classmethod
    def load(cls, path: str) -> Dataset:
        """Read a file written by :meth:`save`. A missing or foreign file raises a clear error."""
        if not os.path.exists(path):
            raise FileNotFoundError(f"dataset file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(
                    robot=str(z["robot"]),
                    x=z["x"],
                    y_alpha=z["y_alpha"],
                    y_theta=z["y_theta"],
                    segment=z["segment"],
                    t=z["t"],
                    x_names=[str(s) for s in z["x_names"]],
                    y_alpha_names=[str(s) for s in z["y_alpha_names"]],
                    y_theta_names=[str(s) for s in z["y_theta_names"]],
                    meta=json.loads(str(z["meta"])),
                )
        except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{path} is not a gpbal dataset file: {err}") from err
