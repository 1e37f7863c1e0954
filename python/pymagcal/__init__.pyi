# Type stubs of pymagcal (the docstrings are in __init__.py).
import datetime as _dt
from typing import Any, Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from . import _core

__version__: str
MODELS: Tuple[str, ...]
STATUSES: Tuple[str, ...]

ArrayLike = npt.ArrayLike
DateLike = Union[str, _dt.date, float]

class ContractViolation(RuntimeError): ...
class GeomagError(ValueError): ...

class CalibrationError(ValueError):
    status: str
    reason_code: str
    reason: str
    def __init__(self, status: str, reason_code: str, reason: str) -> None: ...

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
    @property
    def ok(self) -> bool: ...
    @property
    def accepted(self) -> bool: ...
    @property
    def scale_factors(self) -> Optional[np.ndarray]: ...
    def raise_for_status(self) -> "Calibration": ...
    def apply(self, samples: ArrayLike) -> np.ndarray: ...
    def as_dict(self) -> Dict[str, Any]: ...

def fit(samples: ArrayLike, field: Optional[float] = None,
        location: Optional[Sequence[float]] = None, date: Optional[DateLike] = None,
        model: str = "auto", *, field_model: str = "igrf14", unit: Optional[str] = None,
        min_coverage: float = 0.05, alpha: float = 0.01, diagnostics: bool = True,
        refine: bool = True, robust: Optional[str] = "auto", robust_scale: float = 0.0,
        max_iterations: int = 200, prior: Optional[str] = "physical") -> Calibration: ...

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
