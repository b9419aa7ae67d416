"""Type stubs of the native module (the Rust crate `unicorrn-python`)."""

from os import PathLike
from pathlib import Path
from typing import Any, Literal, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Array = npt.NDArray[Any]
_Intrinsics = Union[Tuple[float, float, float, float], Sequence[float], npt.NDArray[np.float64]]
_Color = Literal["rgb", "bgr"]

__version__: str

class Matches:
    """The kept correspondences of one request, in the inputs' own units."""

    @property
    def queries(self) -> npt.NDArray[np.float64]: ...
    @property
    def matches(self) -> npt.NDArray[np.float64]: ...
    @property
    def confidence(self) -> npt.NDArray[np.float32]: ...
    @property
    def index(self) -> npt.NDArray[np.int64]: ...
    @property
    def pose(self) -> Optional[dict[str, Any]]: ...
    @property
    def direction(self) -> Literal["img2img", "img2pcd", "pcd2img", "pcd2pcd"]: ...
    @property
    def query_space(self) -> Literal["pixels", "points"]: ...
    @property
    def match_space(self) -> Literal["pixels", "points"]: ...
    @property
    def seconds(self) -> float: ...
    @property
    def started_at(self) -> float: ...
    def __len__(self) -> int: ...

class Model:
    """The UniCorrn model, loaded once and shared by every request and thread."""

    @staticmethod
    def load(
        weights: Optional[_Path] = None,
        preset: str = "large-stage2",
        config: Optional[_Path] = None,
        threads: Optional[int] = None,
        precision: Literal["f32", "bf16"] = "f32",
    ) -> "Model": ...
    @property
    def config(self) -> str: ...
    @property
    def weights(self) -> Path: ...
    @property
    def threads(self) -> int: ...
    @property
    def precision(self) -> str: ...
    @property
    def network_size(self) -> Tuple[int, int]: ...
    def match(
        self,
        img_a: npt.NDArray[np.uint8],
        img_b: npt.NDArray[np.uint8],
        queries: Optional[_Array] = None,
        grid_step: Optional[int] = None,
        mode: Literal["coarse", "coarse-to-fine", "cycle"] = "coarse",
        min_confidence: Optional[float] = None,
        intrinsics: Optional[_Intrinsics] = None,
        threshold: float = 1.0,
        cycle_radius: float = 1.0,
        color: _Color = "rgb",
        seed: int = 0,
    ) -> Matches: ...
    def locate(
        self,
        image: npt.NDArray[np.uint8],
        points: _Array,
        reverse: bool = False,
        queries: Optional[_Array] = None,
        grid_step: Optional[int] = None,
        max_queries: int = 2000,
        voxel_size: float = 0.02,
        intrinsics: Optional[_Intrinsics] = None,
        threshold: float = 8.0,
        min_confidence: Optional[float] = None,
        color: _Color = "rgb",
        seed: int = 0,
    ) -> Matches: ...
    def register(
        self,
        src: _Array,
        tgt: _Array,
        cycle: bool = True,
        max_queries: Optional[int] = None,
        queries: Optional[_Array] = None,
        cycle_radius: float = 0.02,
        voxel_size: float = 0.02,
        threshold: float = 0.05,
        min_confidence: Optional[float] = None,
        seed: int = 0,
    ) -> Matches: ...

def read_image(path: _Path) -> npt.NDArray[np.uint8]: ...
def read_cloud(path: _Path) -> npt.NDArray[np.float64]: ...
def rigid(
    src: _Array,
    tgt: _Array,
    threshold: float,
    confidence: float = 0.999,
    max_iterations: int = 10000,
    seed: int = 0,
) -> dict[str, Any]: ...
def pnp(
    pixels: _Array,
    points: _Array,
    intrinsics: _Intrinsics,
    threshold: float = 8.0,
    confidence: float = 0.999,
    max_iterations: int = 10000,
    seed: int = 0,
) -> dict[str, Any]: ...
def essential(
    pixels1: _Array,
    pixels2: _Array,
    intrinsics: _Intrinsics,
    threshold: float = 1.0,
    intrinsics2: Optional[_Intrinsics] = None,
    confidence: float = 0.999,
    max_iterations: int = 10000,
    seed: int = 0,
) -> dict[str, Any]: ...
