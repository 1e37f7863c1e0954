"""pymagcal: magcal's magnetometer calibration library from numpy.

The engine is magcal's C++ library (the two-step estimator of Gebre-Egziabher et al., its
streaming accumulator of normal equations, the sphere/axis/full models and their automatic
choice, the coverage and Cramer-Rao diagnostics), bound with nanobind in ``pymagcal._core``.

Arrays and copies. Samples are ``(N, 3)`` (a triad) or ``(N, 2)`` (a level pair) arrays, one
reading per row, in the sensor frame, any unit (the field strength, when given, in the same
unit). ``float32`` and ``float64`` arrays that are C-contiguous are passed to the library
without a copy; an array of another dtype (integers, float16, ...) is converted to
``float64`` and a non-contiguous one (a column slice, a transposed view) is made contiguous,
which copies it once. Results come back in the dtype of the samples.

Failures. What the data decide (too few samples, planar motion, not an ellipsoid) comes back
as a value: ``Calibration.status`` and ``Calibration.reason`` say why, and
``Calibration.ok`` is false. Where no result can be returned at all (a wrong shape, an unknown
model name, a field model that cannot be evaluated there) a Python exception is raised:
``ValueError``, ``GeomagError`` (a ``ValueError``), or ``CalibrationError`` from
``Calibration.raise_for_status()``. ``export()`` follows the same rule: a calibration the
firmware's parameters cannot carry is ``ExportResult.ok`` False with the reason, and
``ExportResult.raise_for_status()`` raises ``ExportError``. A contract violation inside the C++ library arrives as
``ContractViolation`` (a ``RuntimeError``); it never aborts the interpreter.
"""

from __future__ import annotations

import datetime as _dt
import math as _math
import operator as _operator
import os as _os
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core

__all__ = [
    "Accumulator",
    "Calibration",
    "CalibrationError",
    "CalibrationFileError",
    "ContractViolation",
    "ExportError",
    "ExportParameter",
    "ExportResult",
    "FIRMWARES",
    "GeomagError",
    "MODELS",
    "STATUSES",
    "calibration_window",
    "decimal_year",
    "export",
    "field",
    "fit",
    "heading",
    "true_heading",
]

__version__ = "0.1.0"

#: The calibration models: sphere (offset and one scale), axis (offset and a scale factor per
#: axis, Gebre-Egziabher et al.'s), full (offset and symmetric soft iron), and auto (the
#: richest that fits significantly better, by an F test on the residuals; batch fit only).
MODELS = ("sphere", "axis", "full", "auto")

#: The library's status codes, in the order of magcal::Status (status.hpp).
STATUSES = (
    "ok",
    "too_few_samples",
    "non_finite_input",
    "invalid_field_strength",
    "degenerate",
    "not_an_ellipsoid",
    "numerical_failure",
    "diverged",
    "invalid_option",
    "not_converged",
)

ContractViolation = _core.ContractViolation
GeomagError = getattr(_core, "GeomagError", ValueError)


class CalibrationError(ValueError):
    """A fit that returned no calibration, raised by ``Calibration.raise_for_status()``.

    ``status`` and ``reason_code`` are the library's machine-readable codes; the message is
    its reason text.
    """

    def __init__(self, status: str, reason_code: str, reason: str) -> None:
        super().__init__(f"{status}: {reason}")
        self.status = status
        self.reason_code = reason_code
        self.reason = reason


def _samples(samples: Any, name: str = "samples", dims: Sequence[int] = (2, 3)) -> np.ndarray:
    """(N, D) C-contiguous float32/float64, copying only when numpy must."""
    a = np.asarray(samples)
    if a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float64)
    if a.ndim == 1 and a.shape[0] == 0:
        a = a.reshape(0, dims[-1])
    if a.ndim != 2 or a.shape[1] not in dims:
        want = " or ".join(f"(N, {d})" for d in dims)
        raise ValueError(f"{name} must be a {want} array, one reading per row; got shape {a.shape}")
    return np.ascontiguousarray(a)


class Calibration:
    """The result of a fit: the calibration, its status and what the fit saw.

    ``hard_iron`` b (sensor frame, the data's unit) and ``correction`` W (unitless) give the
    calibrated field ``W (h - b)``; ``apply()`` computes it. The numbers are meaningful only
    when ``ok``; otherwise ``status``/``reason`` say why (the calibration is then the identity).
    """

    def __init__(self, result: Dict[str, Any], dtype: Any) -> None:
        self._r = result
        self.dtype = np.dtype(dtype)
        self.hard_iron: np.ndarray = np.asarray(result["hard_iron"], dtype=self.dtype)
        self.correction: np.ndarray = np.asarray(result["correction"], dtype=self.dtype)
        self.dim: int = int(result["dim"])
        self.model: str = result["model"]
        self.status: str = result["status"]
        self.reason: str = result["reason"]
        self.reason_code: str = result["reason_code"]
        self.samples: int = int(result["samples"])
        self.rejected: int = int(result["rejected"])
        #: Reference field strength R (data's unit): given, from a field model, or estimated
        #: with det(W) = 1 (then ``field_estimated``).
        self.field_strength: float = float(result["field"])
        self.field_estimated: bool = bool(result["field_estimated"])
        self.residual_rms: float = float(result["residual_rms"])
        #: Largest |W (h - b)| - R; None for a streaming solve, which does not know it.
        self.residual_max: Optional[float] = (
            float(result["residual_max"]) if result["residual_max_known"] else None
        )
        self.coverage: float = float(result["coverage"])
        #: The diagnostics of an ok batch fit (coverage cells, sides, noise, Cramer-Rao bound,
        #: acceptance warnings) as a dict; None for a streaming solve (it keeps no samples).
        self.diagnostics: Optional[Dict[str, Any]] = result.get("diagnostics")
        #: The automatic model choice (candidates and F tests) when model="auto" was asked.
        self.model_choice: Optional[Dict[str, Any]] = result.get("model_choice")
        #: The acceptance gates (include/magcal/fit/quality.hpp, docs/guide/quality.md) as
        #: ``magcal fit`` writes them: ``verdict`` ("accept", "warn" or "reject"), the counts of
        #: failed hard and soft gates, and each gate's value, limit, unit and pass; None for a
        #: streaming solve (it keeps no samples to judge).
        self.quality: Optional[Dict[str, Any]] = result.get("quality")
        #: 1-sigma of the hard iron per axis (data's unit) from the refinement's covariance
        #: (refine.hpp); None for the linear two-step fit, which has none.
        self.sigma: Optional[np.ndarray] = (
            np.asarray(result["hard_iron_sigma"], dtype=self.dtype)
            if result.get("hard_iron_sigma") is not None else None)
        #: 1-sigma of each entry of W, to first order (None without a refinement).
        self.correction_sigma: Optional[np.ndarray] = (
            np.asarray(result["correction_sigma"], dtype=self.dtype)
            if result.get("correction_sigma") is not None else None)
        #: What the refinement did (termination, iterations, costs, noise, outliers), or None.
        self.refinement: Optional[Dict[str, Any]] = (
            result["refinement"] if result.get("refinement", {}).get("refined") else None)
        #: Where the field strength came from: "given", "estimated", or the field model's name.
        self.field_source: str = result.get("field_source", "given")
        #: The field model's output (fit with location and date), else None.
        self.reference_field: Optional[Dict[str, Any]] = result.get("reference_field")
        self.covariance: Optional[np.ndarray] = (
            np.asarray(result["covariance"], dtype=self.dtype) if result["covariance_known"] else None
        )
        #: The data's unit ("nT", "uT", "mG", "G", "T") when the fit was told it (``fit(unit=...)``),
        #: else None; ``export()`` needs one for ArduPilot, PX4, Betaflight and iNav.
        self.unit: Optional[str] = result.get("unit")

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def accepted(self) -> bool:
        """Ok and no hard acceptance gate failed (what ``magcal fit`` exits 0 on, strict)."""
        return self.ok and self.quality is not None and self.quality["verdict"] != "reject"

    @property
    def scale_factors(self) -> Optional[np.ndarray]:
        """Diagonal of the distortion A = W^-1 (None unless ok)."""
        sf = self._r["scale_factors"]
        return None if sf is None else np.asarray(sf, dtype=self.dtype)

    def raise_for_status(self) -> "Calibration":
        """Returns self when ok, else raises CalibrationError with the reason text."""
        if not self.ok:
            raise CalibrationError(self.status, self.reason_code, self.reason)
        return self

    def export(self, to: str = "ardupilot", **options: Any) -> "ExportResult":
        """``pymagcal.export(self, to, **options)``: this calibration as a firmware's parameters."""
        return export(self, to, **options)

    def apply(self, samples: Any) -> np.ndarray:
        """Calibrated field W (h - b) for each row of ``samples`` ((N, dim) or (dim,)), in the
        unit of the field strength. Returns a new array of this calibration's dtype."""
        a = np.asarray(samples, dtype=self.dtype)
        if a.shape[-1] != self.dim:
            raise ValueError(f"samples must have {self.dim} columns, got shape {a.shape}")
        return (a - self.hard_iron) @ self.correction.T

    def as_dict(self) -> Dict[str, Any]:
        """Everything the library returned, as plain Python values."""
        return dict(self._r)

    def __repr__(self) -> str:
        if not self.ok:
            return f"Calibration(status={self.status!r}, reason={self.reason!r})"
        b = np.array2string(self.hard_iron, precision=4)
        return (f"Calibration(model={self.model!r}, hard_iron={b}, field={self.field_strength:.6g}, "
                f"residual_rms={self.residual_rms:.3g})")


from ._export import (FIRMWARES, CalibrationFileError, ExportError, ExportParameter,  # noqa: E402
                      ExportResult, export)


def decimal_year(date: Union[str, _dt.date, float, int]) -> float:
    """Decimal year (UTC) of a date: a float is taken as a decimal year already, a
    ``datetime.date``/``datetime`` or "YYYY-MM-DD" at 0h UTC of that day (NOAA's convention,
    magcal::decimal_year)."""
    if isinstance(date, (float, int)) and not isinstance(date, bool):
        return float(date)
    if isinstance(date, str):
        try:
            date = _dt.date.fromisoformat(date)
        except ValueError as e:
            raise GeomagError(f"date must be YYYY-MM-DD, got {date!r}") from e
    if isinstance(date, _dt.datetime):
        date = date.date()
    if not isinstance(date, _dt.date):
        raise TypeError(f"date must be a str, datetime.date or decimal year, got {type(date).__name__}")
    if not _core.HAVE_GEOMAG:
        start = _dt.date(date.year, 1, 1)
        days = 366 if (date.year % 4 == 0 and date.year % 100 != 0) or date.year % 400 == 0 else 365
        return date.year + (date - start).days / days
    return float(_core.decimal_year(date.year, date.month, date.day))


def _magnetic_dir() -> str:
    env = _os.environ.get("MAGCAL_MAGNETIC_PATH", "")
    if env:
        return env
    here = _os.path.join(_os.path.dirname(__file__), "data", "magnetic")
    return here if _os.path.isfile(_os.path.join(here, "igrf14.wmm")) else ""


def field(latitude: float, longitude: float, height_m: float = 0.0,
          date: Union[str, _dt.date, float] = None, model: str = "igrf14",
          directory: Optional[str] = None) -> Dict[str, Any]:
    """The geomagnetic reference field at a place and date (IGRF-14 or WMM2025, through
    GeographicLib).

    ``latitude``, ``longitude``: geodetic degrees (WGS84); ``height_m``: metres above the WGS84
    ellipsoid; ``date``: "YYYY-MM-DD", a ``datetime.date`` (0h UTC) or a decimal year.
    Returns a dict: north, east, down, total, horizontal (nT, north-east-down), declination,
    inclination (degrees), and the request. Raises GeomagError outside the model's validity
    (no extrapolation) or when the model files cannot be found.
    """
    if not _core.HAVE_GEOMAG:
        raise GeomagError("pymagcal was built without GeographicLib: field() is unavailable")
    if date is None:
        raise ValueError("field() needs a date")
    if model not in ("igrf14", "wmm2025"):
        raise ValueError(f"model must be 'igrf14' or 'wmm2025', got {model!r}")
    year = decimal_year(date)
    d = directory if directory is not None else _magnetic_dir()
    return _core.reference_field(float(latitude), float(longitude), float(height_m), year, model, d)


_NT_PER_UNIT = {"nT": 1.0, "uT": 1000.0, "mG": 100.0, "G": 1.0e5, "T": 1.0e9}


def _resolve_field(samples_dim: int, field_strength: Optional[float],
                   location: Optional[Sequence[float]], date: Any, field_model: str,
                   unit: str) -> Tuple[Optional[float], str, Optional[Dict[str, Any]]]:
    if field_strength is not None and location is not None:
        raise ValueError("give either field or location (and date), not both")
    if location is None:
        if date is not None:
            raise ValueError("date needs a location")
        return (None if field_strength is None else float(field_strength),
                "estimated" if field_strength is None else "given", None)
    if date is None:
        raise ValueError("location needs a date")
    if unit not in _NT_PER_UNIT:
        raise ValueError(f"unit must be one of {sorted(_NT_PER_UNIT)}, got {unit!r}")
    loc = tuple(float(v) for v in location)
    if len(loc) == 2:
        loc = loc + (0.0,)
    if len(loc) != 3:
        raise ValueError("location must be (latitude_deg, longitude_deg[, height_m])")
    ref = field(loc[0], loc[1], loc[2], date, model=field_model)
    strength = (ref["total"] if samples_dim == 3 else ref["horizontal"]) / _NT_PER_UNIT[unit]
    return strength, field_model, ref


def fit(samples: Any, field: Optional[float] = None, location: Optional[Sequence[float]] = None,
        date: Any = None, model: str = "auto", *, field_model: str = "igrf14",
        unit: Optional[str] = None,
        min_coverage: float = 0.05, alpha: float = 0.01, diagnostics: bool = True,
        refine: bool = True, robust: Optional[str] = "auto", robust_scale: float = 0.0,
        max_iterations: int = 200, prior: Optional[str] = "physical",
        threads: int = 0) -> Calibration:
    """Fits a calibration to ``samples`` by the two-step estimator (batch Householder QR).

    ``samples``: (N, 3) or (N, 2) array, one reading per row (sensor frame, any unit).
    ``field``: reference field strength in the data's unit (3-D: total intensity; 2-D:
    horizontal intensity); or ``location`` (lat_deg, lon_deg, height_m) with ``date`` to take it
    from ``field_model`` ("igrf14" or "wmm2025"), the data being in ``unit`` (nT, uT, mG, G, T;
    None: nT for the field model, and not known to the gates; kept as ``Calibration.unit`` for
    ``export()``); or neither, and the field is
    estimated with det(W) = 1. ``Calibration.quality`` holds the acceptance gates, with their
    limits in mG when ``unit`` is given and as fractions of the field otherwise (as
    ``magcal fit`` without a unit).
    ``model``: "sphere", "axis", "full" or "auto" (the default: with the prior and the
    refinement, the simplest model unless a richer one's Laplace-approximated evidence exceeds
    it by a log Bayes factor of 1, the chosen hard iron's sigma widened by what the choice left
    out; with ``prior=None`` or ``refine=False``, the richest model whose fit is significantly
    better by an F test: the soft-iron test at level ``alpha``, in (0, 0.5], divided by the
    square root of the hard-iron variance inflation; the scale-factor test at 5 %; see
    auto_fit.hpp and docs/theory/model-choice.md).
    ``min_coverage``: smallest accepted spread ratio of the samples, in [0, 1).
    ``diagnostics``: also diagnose the fit (coverage cells, Cramer-Rao bound, acceptance
    checks: a second pass over the samples); False leaves ``Calibration.diagnostics`` None
    (the acceptance gates of ``Calibration.quality`` are assessed with them all the same, as
    ``magcal fit`` does, so the pass is made).
    ``refine``: refine the two-step estimate by maximum likelihood (refine.hpp: Levenberg-
    Marquardt on the residual normal to the ellipsoid), which gives ``sigma`` (the hard iron's
    1-sigma) and the covariance; with ``model="auto"`` every candidate is refined and the model is
    chosen on the refined likelihoods (as ``magcal fit`` does). ``robust``: "auto" (the default, as ``magcal fit
    --robust auto``: least squares, fitted again with Cauchy when more of its residuals pass 6
    robust scales than clean Gaussian readings would, at the 1e-3 level; ``refinement["spikes"]``
    gives the test), None (least squares), "huber" or "cauchy" (a robust start, then the loss),
    with ``robust_scale`` (0: 1.4826 x the median |residual|). ``max_iterations``: the
    refinement's limit (when reached the estimate is kept, with the higher likelihood of the two,
    ``status`` stays "ok" and ``refinement["termination"]`` says "max_iterations", as in
    ``magcal fit``). The refinement runs in float64:
    float32 samples are converted for it (a copy) and the result is given back in float32.
    ``refine=False`` is the plain two-step fit (``magcal fit --no-refine``).
    ``prior``: "physical" (the default, as ``magcal fit --prior physical``: the refinement is a
    maximum a posteriori fit with scale factors about 1 (sigma 0.1), off-diagonals about 0
    (sigma 0.1) and the hard iron about 0 (sigma 2 field strengths); ``refinement["prior_share"]``
    says how much of the answer the prior gave) or None (maximum likelihood).
    ``threads``: for the refinement's sums over the samples (``RefineOptions::threads``, as
    ``magcal fit --threads``): 0 (the default) every hardware thread, 1 the calling one alone;
    fewer than 16,384 samples a thread run on fewer; the result differs only in rounding.

    Returns a Calibration whose ``status`` says whether it is usable (data problems are values,
    not exceptions); raises ValueError for arguments that make no fit possible.
    No copy of ``samples`` when it is a C-contiguous float32/float64 array.
    """
    if robust in ("huber", "cauchy") and not refine:
        raise ValueError("robust='huber' or 'cauchy' needs refine=True")
    if robust not in ("auto", None, "huber", "cauchy"):
        raise ValueError(f"robust must be 'auto', None, 'huber' or 'cauchy', got {robust!r}")
    if prior not in (None, "physical"):
        raise ValueError(f"prior must be None or 'physical', got {prior!r}")
    if int(max_iterations) < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
    if isinstance(threads, bool) or _operator.index(threads) < 0:
        raise ValueError(f"threads must be an int of at least 0 (0: every hardware thread), got {threads!r}")
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    a = _samples(samples)
    if unit is not None and unit not in _NT_PER_UNIT:
        raise ValueError(f"unit must be one of {sorted(_NT_PER_UNIT)} or None, got {unit!r}")
    strength, source, ref = _resolve_field(a.shape[1], field, location, date, field_model, unit or "nT")
    if not (0.0 <= min_coverage < 1.0):
        raise ValueError(f"min_coverage must lie in [0, 1), got {min_coverage}")
    if not (0.0 < alpha <= 0.5):
        raise ValueError(f"alpha must lie in (0, 0.5], got {alpha}")
    work = a.astype(np.float64) if (refine and a.dtype != np.float64) else a
    r = _core.fit(work, model, strength, float(min_coverage), float(alpha), bool(diagnostics),
                  bool(refine), robust or "none", float(robust_scale), int(max_iterations),
                  prior or "none", _NT_PER_UNIT[unit] / 100.0 if unit else 0.0, _operator.index(threads))
    r["field_source"] = source
    r["unit"] = unit
    if ref is not None:
        r["reference_field"] = ref
    if not (diagnostics and r["status"] == "ok" and r["diagnostics"]["valid"]):
        r["diagnostics"] = None
    return Calibration(r, a.dtype)


class Accumulator:
    """Streaming two-step calibration in O(1) memory: ``add()`` blocks of readings as they
    arrive, ``solve()`` at any time, ``merge()`` accumulators from other files or processes.

    It holds the Gram matrix of the model's basis about a reference reading (the first accepted
    one, or ``reference``), the counts and the forgetting factor, nothing else: that is what it
    pickles to, so it travels between processes (Dask, multiprocessing, Spark). Merging
    accumulators with different references re-centres exactly. ``dtype`` float64 (default) or
    float32 selects the library's arithmetic; blocks of the other dtype are converted (a copy).
    """

    def __init__(self, dim: int = 3, model: str = "axis", dtype: Any = np.float64,
                 reference: Optional[Sequence[float]] = None,
                 forgetting_factor: float = 1.0) -> None:
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        if model not in ("sphere", "axis", "full"):
            raise ValueError(
                f"model must be 'sphere', 'axis' or 'full' for streaming, got {model!r} (the "
                "automatic choice compares exact residuals, which only the batch fit has)")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype}")
        self.dim = dim
        self.model = model
        cls = self._cls()
        if reference is None:
            self._impl = cls()
        else:
            ref = np.asarray(reference, dtype=self.dtype)
            if ref.shape != (dim,) or not np.all(np.isfinite(ref)):
                raise ValueError(f"reference must be {dim} finite numbers")
            self._impl = cls(ref)
        if forgetting_factor != 1.0:
            self.forgetting_factor = forgetting_factor

    def _cls(self) -> Any:
        suffix = "f" if self.dtype == np.float32 else "d"
        return getattr(_core, f"_Accumulator{suffix}{self.dim}_{self.model}")

    @property
    def forgetting_factor(self) -> float:
        """Exponential forgetting in (0, 1]: before each sample, everything so far is multiplied
        by it (memory about 1 / (1 - lambda) samples); 1 keeps every sample."""
        return float(self._impl.forgetting_factor)

    @forgetting_factor.setter
    def forgetting_factor(self, value: float) -> None:
        if not (0.0 < value <= 1.0):
            raise ValueError(f"forgetting_factor must lie in (0, 1], got {value}")
        self._impl.set_forgetting_factor(value)

    def add(self, samples: Any, weights: Any = None) -> int:
        """Adds a block of readings ((N, dim) array; a single reading (dim,) is taken as one
        row) with optional weights (N,) >= 0. Non-finite readings and bad weights are counted as
        rejected, not added. Returns the number accepted. No copy for a C-contiguous block of
        the accumulator's dtype."""
        a = np.asarray(samples)
        if a.ndim == 1 and a.shape[0] == self.dim:
            a = a.reshape(1, self.dim)
        a = _samples(a, dims=(self.dim,))
        if a.dtype != self.dtype:
            a = a.astype(self.dtype)
        w = None
        if weights is not None:
            w = np.ascontiguousarray(np.asarray(weights, dtype=self.dtype).reshape(-1))
        return int(self._impl.add(a, w))

    def merge(self, other: "Accumulator") -> "Accumulator":
        """Adds ``other``'s sums (same dim, model and dtype) to this one; returns self."""
        if (other.dim, other.model, other.dtype) != (self.dim, self.model, self.dtype):
            raise ValueError("merge needs accumulators of the same dim, model and dtype")
        self._impl.merge(other._impl)
        return self

    def __iadd__(self, other: "Accumulator") -> "Accumulator":
        return self.merge(other)

    @staticmethod
    def merged(accumulators: Any) -> "Accumulator":
        """One accumulator holding the sums of all in ``accumulators`` (an iterable, at least
        one); none of them is changed. The combine step of a tree reduction (Dask, Spark)."""
        it = iter(accumulators)
        try:
            first = next(it)
        except StopIteration:
            raise ValueError("merged() needs at least one accumulator") from None
        out = Accumulator.__new__(Accumulator)
        out.__setstate__(first.__getstate__())
        for a in it:
            out.merge(a)
        return out

    def solve(self, field: Optional[float] = None, min_coverage: float = 0.05) -> Calibration:
        """Solves the first step from the normal equations and extracts the calibration (the
        checks and reason codes of the batch fit). ``residual_max`` is None: the streaming
        solve knows only the RMS (first order)."""
        if not (0.0 <= min_coverage < 1.0):
            raise ValueError(f"min_coverage must lie in [0, 1), got {min_coverage}")
        r = self._impl.solve(None if field is None else float(field), float(min_coverage))
        r["field_source"] = "estimated" if field is None else "given"
        return Calibration(r, self.dtype)

    def reset(self, keep_reference: bool = True) -> None:
        self._impl.reset(keep_reference)

    @property
    def count(self) -> int:
        """Samples accepted with a non-zero weight."""
        return int(self._impl.count)

    @property
    def rejected(self) -> int:
        return int(self._impl.rejected)

    @property
    def reference(self) -> Optional[np.ndarray]:
        """The reading the sums are centred on (None before the first accepted sample)."""
        if not self._impl.has_reference:
            return None
        return np.asarray(self._impl.reference, dtype=self.dtype)

    def __getstate__(self) -> Dict[str, Any]:
        s = self._impl.state()
        return {
            "version": 1,
            "dim": self.dim,
            "model": self.model,
            "dtype": self.dtype.str,
            "gram": np.asarray(s["gram"], dtype=self.dtype),
            "reference": np.asarray(s["reference"], dtype=self.dtype),
            "has_reference": s["has_reference"],
            "forgetting_factor": s["forgetting_factor"],
            "count": s["count"],
            "rejected": s["rejected"],
        }

    def __setstate__(self, s: Dict[str, Any]) -> None:
        if s.get("version") != 1:
            raise ValueError(f"unknown Accumulator state version {s.get('version')!r}")
        self.dim = int(s["dim"])
        self.model = s["model"]
        self.dtype = np.dtype(s["dtype"])
        self._impl = self._cls().from_state(
            np.ascontiguousarray(s["gram"], dtype=self.dtype),
            np.ascontiguousarray(s["reference"], dtype=self.dtype),
            bool(s["has_reference"]), float(s["forgetting_factor"]), int(s["count"]),
            int(s["rejected"]))

    def __repr__(self) -> str:
        return (f"Accumulator(dim={self.dim}, model={self.model!r}, dtype={self.dtype.name}, "
                f"count={self.count}, rejected={self.rejected})")


def heading(field: Any, specific_force: Any = None, *,
            min_horizontal_ratio: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Magnetic heading, degrees east of magnetic north in [0, 360), per row.

    ``field``: calibrated field (Calibration.apply), (N, 2) for a level pair (x forward, y
    right; Gebre-Egziabher et al., eq. 1) or (N, 3) in the body frame with ``specific_force``
    (N, 3) from the accelerometer (pointing up at rest: a level sensor reads (0, 0, -g)) for
    the tilt-compensated heading. Returns (heading_deg, status): heading NaN where the status
    (an array of codes, see STATUSES) is not 0 ("ok"): non-finite input, zero or vertical field,
    pitch of +-90 degrees.
    """
    f = np.asarray(field)
    if f.ndim == 1:
        f = f.reshape(1, -1)
    dtype = f.dtype if f.dtype in (np.float32, np.float64) else np.float64
    f = np.ascontiguousarray(f, dtype=dtype)
    if f.ndim != 2 or f.shape[1] not in (2, 3):
        raise ValueError(f"field must be (N, 2) or (N, 3), got shape {f.shape}")
    if f.shape[1] == 2:
        if specific_force is not None:
            raise ValueError("a level pair (N, 2) takes no specific_force")
        return _core.magnetic_heading_deg(f)
    if specific_force is None:
        raise ValueError("a 3-D field needs specific_force (N, 3) for the tilt compensation")
    a = np.asarray(specific_force)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    a = np.ascontiguousarray(a, dtype=dtype)
    if a.shape != f.shape:
        raise ValueError(f"specific_force must have the shape of field {f.shape}, got {a.shape}")
    ratio = (_math.sqrt(np.finfo(dtype).eps) if min_horizontal_ratio is None
             else float(min_horizontal_ratio))
    return _core.tilt_compensated_heading_deg(f, a, ratio)


def true_heading(magnetic_heading_deg: Any, declination_deg: Any) -> np.ndarray:
    """True heading (degrees east of true north, [0, 360)) = magnetic + declination
    (``field(...)["declination"]``), wrapped."""
    h = np.asarray(magnetic_heading_deg, dtype=np.float64) + np.asarray(declination_deg, dtype=np.float64)
    out = np.mod(h, 360.0)
    return np.where(out >= 360.0, 0.0, out)


def calibration_window(samples: Any, times: Any, min_coverage: float = 0.05) -> Dict[str, Any]:
    """Which part of a log is the calibration (segments.hpp): the log cut where the field
    magnitude's level or spread jumps (a disturbance attached or removed), the segment with the
    most motion whose fit is Ok, grown over the readings on the same ellipsoid.

    ``samples`` (N, 2) or (N, 3) raw readings, ``times`` (N,) seconds, strictly increasing;
    ``min_coverage`` as for fit() (the segments' fits accept what the fit will).
    Returns a dict: status ("ok" or why not), reason, begin/end (rows [begin, end)), t0/t1,
    noise, turn_step_deg, and segments (a list of dicts: begin, end, t0, t1, turn_deg, fit_ok,
    chosen)."""
    h = np.ascontiguousarray(_samples(samples), dtype=np.float64)
    t = np.ascontiguousarray(np.asarray(times, dtype=np.float64).reshape(-1))
    if t.shape[0] != h.shape[0]:
        raise ValueError(f"times must have one entry per reading ({h.shape[0]}), got {t.shape[0]}")
    if not (0 <= min_coverage < 1):
        raise ValueError(f"min_coverage must lie in [0, 1), got {min_coverage!r}")
    return _core.calibration_window(h, t, float(min_coverage))
