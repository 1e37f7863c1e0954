# Type stubs of pymagcal (the docstrings are in __init__.py).
import datetime as _dt
import os
from typing import Any, Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from . import _core

__version__: str
MODELS: Tuple[str, ...]
STATUSES: Tuple[str, ...]
FIRMWARES: Tuple[str, ...]

ArrayLike = npt.ArrayLike
DateLike = Union[str, _dt.date, float]

class ContractViolation(RuntimeError): ...
class GeomagError(ValueError): ...

class CalibrationError(ValueError):
    status: str
    reason_code: str
    reason: str
    def __init__(self, status: str, reason_code: str, reason: str) -> None: ...

class CalibrationFileError(ValueError): ...

class ExportError(ValueError):
    firmware: str
    reason: str
    def __init__(self, firmware: str, reason: str) -> None: ...

class ExportParameter(NamedTuple):
    name: str
    value: float
    integer: bool

class ExportResult:
    firmware: str
    ok: bool
    reason: str
    params: List[ExportParameter]
    warnings: List[str]
    text: str
    def raise_for_status(self) -> "ExportResult": ...
    def as_dict(self) -> Dict[str, Any]: ...

class Calibration:
    dtype: np.dtype
    hard_iron: np.ndarray
    correction: np.ndarray
    dim: int
    model: str
    status: str
    reason: str
    reason_code: str
    samples: int
    rejected: int
    field_strength: float
    field_estimated: bool
    field_source: str
    reference_field: Optional[Dict[str, Any]]
    residual_rms: float
    residual_max: Optional[float]
    coverage: float
    diagnostics: Optional[Dict[str, Any]]
    model_choice: Optional[Dict[str, Any]]
    quality: Optional[Dict[str, Any]]
    sigma: Optional[np.ndarray]
    correction_sigma: Optional[np.ndarray]
    refinement: Optional[Dict[str, Any]]
    covariance: Optional[np.ndarray]
    unit: Optional[str]
    @property
    def ok(self) -> bool: ...
    @property
    def accepted(self) -> bool: ...
    @property
    def scale_factors(self) -> Optional[np.ndarray]: ...
    def raise_for_status(self) -> "Calibration": ...
    def export(self, to: str = "ardupilot", *, unit: Optional[str] = None, index: Optional[int] = None,
               device_id: Optional[int] = None, rotation: Optional[int] = None, sys_id: int = 1,
               lsb_per_gauss: Optional[float] = None, offsets_only: bool = False,
               ros_node: str = "/**", rotation_tolerance_deg: float = 0.1,
               soft_iron_tolerance: float = 0.01,
               ardupilot_offs_max: float = 1800.0) -> ExportResult: ...
    def apply(self, samples: ArrayLike) -> np.ndarray: ...
    def as_dict(self) -> Dict[str, Any]: ...

def fit(samples: ArrayLike, field: Optional[float] = None,
        location: Optional[Sequence[float]] = None, date: Optional[DateLike] = None,
        model: str = "auto", *, field_model: str = "igrf14", unit: Optional[str] = None,
        min_coverage: float = 0.05, alpha: float = 0.01, diagnostics: bool = True,
        refine: bool = True, robust: Optional[str] = "auto", robust_scale: float = 0.0,
        max_iterations: int = 200, prior: Optional[str] = "physical",
        threads: int = 0) -> Calibration: ...

def export(calibration: Union[Calibration, Dict[str, Any], str, "os.PathLike[str]"],
           to: str = "ardupilot", *, unit: Optional[str] = None, index: Optional[int] = None,
           device_id: Optional[int] = None, rotation: Optional[int] = None, sys_id: int = 1,
           lsb_per_gauss: Optional[float] = None, offsets_only: bool = False,
           ros_node: str = "/**", rotation_tolerance_deg: float = 0.1,
           soft_iron_tolerance: float = 0.01, ardupilot_offs_max: float = 1800.0) -> ExportResult: ...

def calibration_window(samples: ArrayLike, times: ArrayLike, min_coverage: float = 0.05) -> Dict[str, Any]: ...

class Accumulator:
    dim: int
    model: str
    dtype: np.dtype
    def __init__(self, dim: int = 3, model: str = "axis", dtype: Any = ...,
                 reference: Optional[Sequence[float]] = None,
                 forgetting_factor: float = 1.0) -> None: ...
    forgetting_factor: float
    def add(self, samples: ArrayLike, weights: Optional[ArrayLike] = None) -> int: ...
    def merge(self, other: "Accumulator") -> "Accumulator": ...
    def __iadd__(self, other: "Accumulator") -> "Accumulator": ...
    @staticmethod
    def merged(accumulators: Iterable["Accumulator"]) -> "Accumulator": ...
    def solve(self, field: Optional[float] = None, min_coverage: float = 0.05) -> Calibration: ...
    def reset(self, keep_reference: bool = True) -> None: ...
    @property
    def count(self) -> int: ...
    @property
    def rejected(self) -> int: ...
    @property
    def reference(self) -> Optional[np.ndarray]: ...
    def __getstate__(self) -> Dict[str, Any]: ...
    def __setstate__(self, state: Dict[str, Any]) -> None: ...

def decimal_year(date: Union[DateLike, int]) -> float: ...
def field(latitude: float, longitude: float, height_m: float = 0.0,
          date: Optional[DateLike] = None, model: str = "igrf14",
          directory: Optional[str] = None) -> Dict[str, Any]: ...
def heading(field: ArrayLike, specific_force: Optional[ArrayLike] = None, *,
            min_horizontal_ratio: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]: ...
def true_heading(magnetic_heading_deg: ArrayLike, declination_deg: ArrayLike) -> np.ndarray: ...
