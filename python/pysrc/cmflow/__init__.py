"""cmflow from Python: trained 4D-radar scene-flow models, sample stores, metrics.

The work is done by cmflow's Rust libraries (the ``_native`` extension); this layer converts
array-likes to the dtypes they take and decodes results. Clouds are as the store keeps them:
``(N, 5)`` rows ``x, y, z, RCS, v_r`` in each frame's own radar coordinates.

>>> import cmflow
>>> model = cmflow.Model.load("runs/demo/runs/cmflow")
>>> pair = cmflow.Store("runs/demo/store").split("test")[0]
>>> out = model.predict(pair["pc1"], pair["pc2"], dt=pair["dt"])
>>> out["flow"].shape, out["transform"].shape
"""

import json

import numpy as np

from . import _native

__version__ = _native.__version__

__all__ = ["Model", "Store", "metrics", "doppler_ego_velocity", "__version__"]


def _floats(name, a, width):
    """``a`` as a C-contiguous float32 array of shape (N, width), or a ValueError naming it."""
    try:
        arr = np.ascontiguousarray(a, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not an array of numbers ({e})") from None
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name}: expected shape (N, {width}), got {arr.shape}")
    return arr


def _mask(name, a, dtype):
    arr = np.ascontiguousarray(a)
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    return arr.astype(dtype)


class Model:
    """A trained cmflow run (the folder ``cmflow train`` wrote), on the CPU."""

    def __init__(self, native):
        self._native = native

    @classmethod
    def load(cls, run_dir, checkpoint=None):
        """Loads ``run_dir`` (``config.json`` and ``best.safetensors``, or ``checkpoint``)."""
        return cls(_native.Model.load(str(run_dir), None if checkpoint is None else str(checkpoint)))

    @property
    def kind(self):
        """``"cmflow"``, ``"cmflow-t"`` or ``"raflow"``."""
        return self._native.kind

    def predict(self, pc1, pc2, dt=None):
        """Scene flow of one frame pair.

        ``pc1`` (N, 5) and ``pc2`` (M, 5): ``x, y, z, RCS, v_r``. ``dt``: seconds between the
        frames (default 0.1, VoD's radar). Returns a dict: ``flow`` (N, 3) float32,
        ``static_prob`` (N,) float32 (``None`` for RaFlow), ``static_mask`` (N,) bool and
        ``transform`` (4, 4) float32, the radar's motion frame 1 → frame 2. CMFlow(T)'s state is
        not carried between calls (each pair starts it afresh).
        """
        dt = 0.1 if dt is None else float(dt)
        return self._native.predict(_floats("pc1", pc1, 5), _floats("pc2", pc2, 5), dt)


class Store:
    """A sample store (``cmflow prepare``'s output)."""

    def __init__(self, path):
        self._native = _native.Store(str(path))

    def splits(self):
        """The splits the store has (``"train"``, ``"val"``, ``"test"``)."""
        return self._native.splits()

    def split(self, name):
        """Every sample of split ``name`` as a dict of numpy arrays under the store's names
        (``pc1``, ``pc2``, ``radar2_from_radar1``, ``gt_flow``, ``gt_static``, the pseudo
        labels, …, plus ``id``, ``clip``, ``frame1``, ``frame2``, ``dt``), in manifest order."""
        return self._native.split(name)


def metrics(points, pred_flow, gt_flow, gt_static, pred_static=None, pred_transform=None,
            gt_transform=None, gt_fg=None, dt=0.1):
    """Every per-frame metric of ``cmflow eval`` (SPEC §5 and the three-way EPE) for one frame.

    ``points``, ``pred_flow``, ``gt_flow``: (N, 3); ``gt_static``: (N,) 1 = static;
    ``pred_static``: (N,) bool; transforms (4, 4) row-major frame 1 → frame 2; ``gt_fg``: (N,)
    1 = inside an annotated box. Returns a dict (``epe``, ``acc_s``, ``acc_r``, ``rne``, …;
    ``None`` where a metric is undefined).
    """
    text = _native.metrics_json(
        _floats("points", points, 3),
        _floats("pred_flow", pred_flow, 3),
        _floats("gt_flow", gt_flow, 3),
        _mask("gt_static", gt_static, np.uint8),
        None if pred_static is None else _mask("pred_static", pred_static, np.bool_),
        None if pred_transform is None else _floats("pred_transform", pred_transform, 4),
        None if gt_transform is None else _floats("gt_transform", gt_transform, 4),
        None if gt_fg is None else _mask("gt_fg", gt_fg, np.uint8),
        float(dt),
    )
    return json.loads(text)


def doppler_ego_velocity(points, v_r):
    """The radar's velocity over the static world from its own Doppler (no labels): a robust
    fit of ``v_r = -d · v`` over the returns. ``points`` (N, 3), ``v_r`` (N,) m/s. Returns
    ``(velocity (3,) m/s in the radar frame, inliers (N,) bool, residual sigma m/s)``."""
    return _native.doppler_ego_velocity(
        _floats("points", points, 3), np.ascontiguousarray(v_r, dtype=np.float32).ravel()
    )
