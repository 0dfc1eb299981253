from os import PathLike
from typing import Any, Optional, TypedDict, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, PathLike[str]]

class Prediction(TypedDict):
    flow: npt.NDArray[np.float32]
    static_prob: Optional[npt.NDArray[np.float32]]
    static_mask: npt.NDArray[np.bool_]
    transform: npt.NDArray[np.float32]

class Model:
    @classmethod
    def load(cls, run_dir: _Path, checkpoint: Optional[_Path] = ...) -> "Model": ...
    @property
    def kind(self) -> str: ...
    def predict(self, pc1: npt.ArrayLike, pc2: npt.ArrayLike, dt: Optional[float] = ...) -> Prediction: ...

class Store:
    def __init__(self, path: _Path) -> None: ...
    def splits(self) -> list[str]: ...
    def split(self, name: str) -> list[dict[str, Any]]: ...

def metrics(
    points: npt.ArrayLike,
    pred_flow: npt.ArrayLike,
    gt_flow: npt.ArrayLike,
    gt_static: npt.ArrayLike,
    pred_static: Optional[npt.ArrayLike] = ...,
    pred_transform: Optional[npt.ArrayLike] = ...,
    gt_transform: Optional[npt.ArrayLike] = ...,
    gt_fg: Optional[npt.ArrayLike] = ...,
    dt: float = ...,
) -> dict[str, Any]: ...

def doppler_ego_velocity(
    points: npt.ArrayLike, v_r: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_], float]: ...
