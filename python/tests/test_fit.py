"""The batch fit against ground truth, float32 and float64, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest

import pymagcal
from conftest import FIELD, TRUTHS, simulate

DTYPES = [np.float32, np.float64]
# Tolerances per scalar type, as the C++ suite (STYLE.md): the noise (sigma = 0.05, 0.1 % of
# R) sets the statistical error at N = 4000 to ~0.003 in b and ~1e-4 in W; float adds ~1e-4 R.
TOL_B = {np.float32: 0.05, np.float64: 0.03}
TOL_W = {np.float32: 2e-3, np.float64: 1e-3}


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("model", ["sphere", "axis", "full"])
def test_recovers_truth_with_given_field(rng, model, dtype):
    a, b = TRUTHS[model]
    h = simulate(rng, 4000, a, b, FIELD, 0.05).astype(dtype)
    cal = pymagcal.fit(h, field=FIELD, model=model)
    assert cal.ok, cal.reason
    assert cal.model == model
    assert cal.hard_iron.dtype == dtype and cal.correction.dtype == dtype
    np.testing.assert_allclose(cal.hard_iron, b, atol=TOL_B[dtype])
    np.testing.assert_allclose(cal.correction, np.linalg.inv(a), atol=TOL_W[dtype])
    # The calibrated field lies on the sphere of radius R.
    m = np.linalg.norm(cal.apply(h), axis=1)
    assert abs(m.mean() - FIELD) < 0.01
    assert cal.residual_rms < 0.1
    assert cal.diagnostics is not None and cal.diagnostics["valid"]
    assert cal.diagnostics["cells_visited"] == 72


@pytest.mark.parametrize("dtype", DTYPES)
def test_field_estimated_when_not_given(rng, dtype):
    a, b = TRUTHS["axis"]
    h = simulate(rng, 3000, a, b, FIELD, 0.05).astype(dtype)
    cal = pymagcal.fit(h, model="axis")
    assert cal.ok and cal.field_estimated and cal.field_source == "estimated"
    np.testing.assert_allclose(cal.hard_iron, b, atol=TOL_B[dtype])
    # det(W) = 1 fixes the scale: W is the truth's up to a common factor.
    np.testing.assert_allclose(np.linalg.det(cal.correction.astype(float)), 1.0, rtol=1e-4)
    w = np.linalg.inv(a)
    np.testing.assert_allclose(cal.correction / cal.correction[0, 0], w / w[0, 0], atol=2e-3)


@pytest.mark.parametrize("truth", ["sphere", "axis", "full"])
def test_auto_chooses_the_model_of_the_truth(rng, truth):
    a, b = TRUTHS[truth]
    h = simulate(rng, 4000, a, b, FIELD, 0.05)
    cal = pymagcal.fit(h, field=FIELD)  # model="auto" is the default
    assert cal.ok
    assert cal.model == truth, cal.model_choice
    assert set(cal.model_choice["candidates"]) == {"sphere", "axis", "full"}


@pytest.mark.parametrize("dtype", DTYPES)
def test_level_pair(rng, dtype):
    a = np.diag([1.1, 0.9])
    b = np.array([7.0, -4.0])
    h = simulate(rng, 2000, a, b, 20.0, 0.02, dim=2).astype(dtype)
    cal = pymagcal.fit(h, field=20.0, model="axis")
    assert cal.ok and cal.dim == 2
    np.testing.assert_allclose(cal.hard_iron, b, atol=0.02)
    np.testing.assert_allclose(cal.correction, np.linalg.inv(a), atol=2e-3)


def test_float32_agrees_with_float64(rng):
    a, b = TRUTHS["full"]
    h = simulate(rng, 4000, a, b, FIELD, 0.05)
    c64 = pymagcal.fit(h, field=FIELD, model="full")
    c32 = pymagcal.fit(h.astype(np.float32), field=FIELD, model="full")
    np.testing.assert_allclose(c32.hard_iron, c64.hard_iron, atol=1e-3 * FIELD)
    np.testing.assert_allclose(c32.correction, c64.correction, atol=1e-3)


def test_other_layouts_and_dtypes_are_converted(rng):
    a, b = TRUTHS["axis"]
    h = simulate(rng, 2000, a, b, FIELD, 0.05)
    ref = pymagcal.fit(h, field=FIELD, model="axis")
    wide = np.hstack([h, np.zeros((len(h), 1))])[:, :3]  # a non-contiguous view
    assert not wide.flags.c_contiguous
    np.testing.assert_array_equal(pymagcal.fit(wide, field=FIELD, model="axis").hard_iron, ref.hard_iron)
    fortran = np.asfortranarray(h)
    np.testing.assert_array_equal(pymagcal.fit(fortran, field=FIELD, model="axis").hard_iron, ref.hard_iron)
    ints = np.round(h * 100).astype(np.int32)  # counts: converted to float64
    ci = pymagcal.fit(ints, field=FIELD * 100, model="axis")
    assert ci.ok and ci.hard_iron.dtype == np.float64
    np.testing.assert_allclose(ci.hard_iron / 100, b, atol=0.05)


# ---- refusals: values where a result exists, exceptions where none can ----------------------

def test_nan_sample_is_a_status(rng):
    a, b = TRUTHS["axis"]
    h = simulate(rng, 500, a, b, FIELD, 0.05)
    h[17, 1] = np.nan
    cal = pymagcal.fit(h, field=FIELD, model="axis")
    assert not cal.ok
    assert cal.status == "non_finite_input" and cal.reason_code == "non_finite_sample"
    assert "sample 17 of 500" in cal.reason
    with pytest.raises(pymagcal.CalibrationError, match="sample 17 of 500"):
        cal.raise_for_status()


@pytest.mark.parametrize("n", [0, 1, 5])
def test_too_few_samples(n, rng):
    h = rng.standard_normal((n, 3))
    cal = pymagcal.fit(h, field=1.0, model="axis")
    assert cal.status == "too_few_samples"
    assert cal.reason_code == ("no_samples" if n == 0 else "too_few_samples")
    if n:
        assert f"{n} sample" in cal.reason and "6 parameters" in cal.reason
    assert cal.diagnostics is None
    np.testing.assert_array_equal(cal.correction, np.eye(3))  # identity when not ok


def test_empty_list_is_too_few_samples():
    assert pymagcal.fit([], model="sphere").status == "too_few_samples"


def test_planar_motion_names_the_unexcited_axis(rng):
    u = rng.standard_normal((1000, 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    h = np.column_stack([40 * u, np.full(1000, 12.0)]) + 0.01 * rng.standard_normal((1000, 3))
    cal = pymagcal.fit(h, field=FIELD, model="axis")
    assert cal.status == "degenerate"
    assert cal.reason_code == "planar_axis"
    assert "does not excite the z axis" in cal.reason


def test_invalid_arguments_raise(rng):
    h = rng.standard_normal((100, 3))
    with pytest.raises(ValueError, match=r"\(N, 2\) or \(N, 3\)"):
        pymagcal.fit(np.zeros((10, 4)))
    with pytest.raises(ValueError, match=r"\(N, 2\) or \(N, 3\)"):
        pymagcal.fit(np.zeros(9))
    with pytest.raises(ValueError, match="model must be"):
        pymagcal.fit(h, model="ellipse")
    with pytest.raises(ValueError, match="min_coverage"):
        pymagcal.fit(h, min_coverage=1.0)
    for bad in (0.0, 0.6, float("nan")):
        with pytest.raises(ValueError, match=r"alpha must lie in \(0, 0.5\]"):
            pymagcal.fit(h, alpha=bad)
    with pytest.raises(ValueError, match="not both"):
        pymagcal.fit(h, field=1.0, location=(0, 0, 0), date="2025-01-01")
    with pytest.raises(ValueError, match="robust must be"):
        pymagcal.fit(h, robust="tukey")
    with pytest.raises(ValueError, match="needs refine=True"):
        pymagcal.fit(h, refine=False, robust="huber")


def test_bad_field_strength_is_a_status(rng):
    a, b = TRUTHS["axis"]
    h = simulate(rng, 500, a, b, FIELD, 0.05)
    cal = pymagcal.fit(h, field=-3.0, model="axis")
    assert cal.status == "invalid_field_strength"
    assert "positive and finite (got -3)" in cal.reason


def test_contract_violation_is_an_exception_not_an_abort():
    with pytest.raises(pymagcal.ContractViolation, match="forgetting factor must lie in"):
        pymagcal._core._contract_violation_for_test()
    # The interpreter and the module are still usable.
    assert pymagcal.fit(np.zeros((0, 3))).status == "too_few_samples"


# ---- the maximum-likelihood refinement (refine.hpp) ------------------------------------------

@pytest.mark.parametrize("model", ["axis", "full"])
def test_refinement_gives_a_sigma_that_matches_the_bound_and_the_error(rng, model):
    a, b = TRUTHS[model]
    h = simulate(rng, 3000, a, b, FIELD, 0.5)  # 1 % noise: the errors are visible
    plain = pymagcal.fit(h, field=FIELD, model=model, refine=False)
    cal = pymagcal.fit(h, field=FIELD, model=model)  # refine=True is the default
    assert plain.sigma is None and plain.refinement is None
    assert cal.ok and cal.refinement["refined"] and cal.refinement["termination"] != "max_iterations"
    assert cal.sigma.shape == (3,) and np.all(cal.sigma > 0)
    # The refined sigma agrees with the Cramer-Rao bound at the estimate (same information).
    crlb = np.asarray(cal.diagnostics["hard_iron_sigma_crlb"])
    np.testing.assert_allclose(cal.sigma, crlb, rtol=0.3)
    # And it describes the actual error: within 4 sigma per axis.
    assert np.all(np.abs(cal.hard_iron - b) < 4 * cal.sigma), (cal.hard_iron - b, cal.sigma)
    assert cal.refinement["noise_sigma"] == pytest.approx(0.5, rel=0.1)


def test_robust_refinement_resists_spikes(rng):
    a, b = TRUTHS["axis"]
    h = simulate(rng, 3000, a, b, FIELD, 0.05)
    # 2 % of the readings off by about half the field: the two-step still finds an ellipsoid
    # (its robust start needs one) but a biased one.
    spikes = rng.choice(len(h), 60, replace=False)
    h[spikes] += rng.standard_normal((60, 3)) * 0.3 * FIELD
    plain = pymagcal.fit(h, field=FIELD, model="axis", refine=False)
    robust = pymagcal.fit(h, field=FIELD, model="axis", robust="cauchy")
    assert robust.ok and robust.refinement["loss"] == "cauchy"
    assert plain.ok and robust.refinement["outliers"] >= 50
    err_plain = np.abs(plain.hard_iron - b).max()
    err_robust = np.abs(robust.hard_iron - b).max()
    assert err_robust < 0.05 < err_plain, (err_robust, err_plain)
    # The default, robust="auto": the spike test fires on the plain fit and Cauchy refits.
    auto = pymagcal.fit(h, field=FIELD, model="axis")
    assert auto.ok and auto.refinement["loss"] == "cauchy"
    t = auto.refinement["spikes"]
    assert t["found"] and t["refitted"] and t["count"] > t["critical"] >= 0
    assert np.abs(auto.hard_iron - b).max() < 0.05 < err_plain
    ls = pymagcal.fit(h, field=FIELD, model="axis", robust=None)
    assert ls.refinement["spikes"] is None and ls.refinement["loss"] == "none"


def test_threads_agree_with_one_thread(rng):
    # 40,000 readings: two parts of at least 16,384 each when two threads are asked for.
    a, b = TRUTHS["full"]
    h = simulate(rng, 40000, a, b, FIELD, 0.25)
    one = pymagcal.fit(h, field=FIELD, threads=1)
    two = pymagcal.fit(h, field=FIELD, threads=2)
    assert one.ok and two.ok and one.model == two.model
    assert one.refinement["iterations"] == two.refinement["iterations"]
    assert np.abs(two.hard_iron - one.hard_iron).max() < 1e-9 * FIELD
    assert np.abs(two.correction - one.correction).max() < 1e-11
    assert np.allclose(two.sigma, one.sigma, rtol=1e-7, atol=0)
    assert pymagcal.fit(h[:2000], field=FIELD).ok  # threads=0, the default: the machine's
    with pytest.raises(ValueError, match="threads"):
        pymagcal.fit(h, field=FIELD, threads=-1)
    with pytest.raises((ValueError, TypeError)):
        pymagcal.fit(h, field=FIELD, threads=2.5)


def test_float32_refinement_runs_in_double_and_returns_float32(rng):
    a, b = TRUTHS["full"]
    h = simulate(rng, 2000, a, b, FIELD, 0.05)
    c32 = pymagcal.fit(h.astype(np.float32), field=FIELD, model="full")
    c64 = pymagcal.fit(h.astype(np.float32).astype(np.float64), field=FIELD, model="full")
    assert c32.hard_iron.dtype == np.float32 and c32.sigma.dtype == np.float32
    np.testing.assert_allclose(c32.hard_iron, c64.hard_iron, rtol=1e-6)


def test_fit_quality_gates(rng):
    """Calibration.quality: the acceptance gates of magcal fit (quality.hpp), in mG when the unit
    is given, as fractions of the field otherwise; `accepted` false when a hard gate fails."""
    a, b = TRUTHS["axis"]
    h = simulate(rng, 800, a, b, FIELD, 0.05)
    gate = lambda cal, name: {g["name"]: g for g in cal.quality["gates"]}[name]  # noqa: E731
    cal = pymagcal.fit(h, field=FIELD)
    assert cal.ok and cal.accepted and cal.quality["verdict"] == "accept"
    assert cal.quality["hard_failures"] == 0 and gate(cal, "residual")["unit"] == "R"
    assert gate(cal, "residual")["value"] == pytest.approx(cal.residual_rms / FIELD, rel=1e-12)
    in_ut = pymagcal.fit(h, field=FIELD, unit="uT")  # 1 uT = 10 mG
    assert gate(in_ut, "residual")["unit"] == "mG"
    assert gate(in_ut, "residual")["value"] == pytest.approx(10.0 * in_ut.residual_rms, rel=1e-12)
    few = pymagcal.fit(h[:30], field=FIELD, model="axis")
    assert few.ok and not few.accepted and few.quality["verdict"] == "reject"
    assert not gate(few, "samples_per_parameter")["pass"]
    with pytest.raises(ValueError, match="unit must be one of"):
        pymagcal.fit(h, field=FIELD, unit="furlongs")
