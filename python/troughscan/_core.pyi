"""Type stubs of the Rust extension (``rust/troughscan-py``). Private: use the Python API."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

class MeshIndex:
    def __init__(self, vertices: npt.NDArray[np.float64], triangles: npt.NDArray[np.int64]) -> None: ...
    def nbytes(self) -> int: ...
    def cast_rays(
        self, origins: npt.NDArray[np.float64], directions: npt.NDArray[np.float64], t_max: float
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]]: ...
    def cast_grid(
        self, origin: list[float], r_world_scan: npt.NDArray[np.float64], el_top: float, del_: float,
        nrows: int, az0: float, daz: float, ncols: int,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]: ...
    def simulate_scan(
        self, parts: npt.NDArray[np.uint8], materials: list[dict[str, Any]], origin: list[float],
        r_world_scan: npt.NDArray[np.float64], grid: tuple[float, float, int, float, float, int],
        model: dict[str, Any], seed: int, scan_id: int,
    ) -> dict[str, np.ndarray]: ...
