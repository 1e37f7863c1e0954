// magcal internals: the one damped Gauss-Newton (Levenberg-Marquardt) solver of refine.hpp,
// alignment.hpp and joint.hpp, on normal equations summed over the samples in fixed memory.
//
// A problem of P parameters (fixed at compile time) supplies, for its own State x:
//     Eval evaluate(const State& x)   the cost sum_k r_k^2 (or a robust loss of r_k) and the
//                                     normal equations at x: h = J'J (P x P) and g = J'r (P),
//                                     summed over the samples (members valid, cost, h, g);
//     State plus(const State& x, const Step& d)   x moved by d (vector addition, or an SO(3)
//                                     increment for a rotation);
//     bool accept(State& trial, const Eval& at_trial, const Eval& current)   whether a trial
//                                     that lowered the cost is kept (the same samples took part,
//                                     the state within its bounds); it may tidy the state kept
//                                     (re-orthonormalise a rotation); the evaluation stays the
//                                     trial's.
// No Jacobian is stored: a pass over the samples forms h and g directly, so the memory is
// O(P^2) whatever the number of samples.
//
// Each iteration solves (h + mu D) d = -g, D = diag(h) with its entries floored at epsilon
// times their largest (Marquardt's scaling), and keeps the step only when the cost falls, so the
// result is never worse than the start. The damping mu follows one of two rules (LmOptions::
// damping): Nielsen's (H. B. Nielsen, "Damping parameter in Marquardt's method", IMM-REP-1999-05,
// Technical University of Denmark, 1999), driven by the gain ratio of the actual to the
// predicted decrease, or the classic x10 / /10. Stop tests (Termination): the scaled gradient,
// the step in its own standard deviations, the relative decrease of the cost, no damped step
// that lowers the cost, the iteration limit.
#pragma once

#include "magcal/core/summary.hpp"
#include "magcal/detail/small_dense.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace magcal::detail {

/// How the damping moves after a step.
enum class Damping : std::uint8_t {
  /// Nielsen (1999): after a kept step mu *= max(1/3, 1 - (2 gain - 1)^3) (gain: actual over
  /// predicted decrease), after a refused one mu *= nu, nu *= 2 (nu back to 2 when one is kept).
  Nielsen,
  /// mu /= 10 after a kept step, mu *= 10 after a refused one.
  Tenfold,
};

/// When the step test (LmOptions::step_tolerance) is applied.
enum class StepTest : std::uint8_t {
  /// To each proposed step while the damping is small (mu <= 1e-2), before it is evaluated: the
  /// solve stops without taking it, so the endgame costs no pass over the samples.
  Proposed,
  /// To each step kept: the solve stops after taking it.
  Taken,
};

/// Options of lm_minimise(). A negative tolerance turns its test off.
template <typename Scalar>
struct LmOptions {
  int max_iterations = 100;  ///< iterations that may lower the cost (>= 0)
  /// Stop when max_p |g_p| / sqrt(h_pp cost) (the largest cosine between the residuals and a
  /// column of J) is at most this.
  Scalar gradient_tolerance = Scalar(-1);
  /// Stop when sqrt(d' h d / sigma^2), sigma^2 = cost / dof (the step in its own standard
  /// deviations) is at most this; see step_test.
  Scalar step_tolerance = Scalar(-1);
  /// Stop when a kept step lowers the cost by at most this fraction of it.
  Scalar cost_tolerance = Scalar(-1);
  /// Initial mu, relative to the diagonal of h (> 0).
  Scalar initial_damping = Scalar(1e-4);
  Damping damping = Damping::Nielsen;
  StepTest step_test = StepTest::Proposed;
};

/// Minimises `problem` from `x` (updated to the best point found), whose evaluation `ev` the
/// caller has made (updated with it). `dof`: the residuals' degrees of freedom (samples minus
/// free parameters; > 0 when the step test is on). `active`: the parameters that take part (the
/// first `active` of P; the others' rows and columns of h must be those of the identity and
/// their g zero, so their step is zero). Returns the iterations, why it stopped, and the costs
/// at the start and the end. Allocates nothing; never fails (a start that no step improves ends
/// NoDescent with x unchanged).
template <int P, typename Problem, typename Scalar>
LmSummary<Scalar> lm_minimise(const Problem& problem, typename Problem::State& x,
                              typename Problem::Eval& ev, const LmOptions<Scalar>& options,
                              Scalar dof, int active = P) noexcept {
  using Step = Eigen::Matrix<Scalar, P, 1>;
  using Normal = Eigen::Matrix<Scalar, P, P>;
  constexpr Scalar eps = std::numeric_limits<Scalar>::epsilon();
  LmSummary<Scalar> s;
  s.initial_cost = ev.cost;
  Scalar mu = options.initial_damping;
  Scalar nu = Scalar(2);  // Nielsen's growth factor of mu after refused steps
  Termination term = Termination::MaxIterations;
  int it = 0;
  while (true) {
    if (options.gradient_tolerance >= Scalar(0)) {
      Scalar gmax = Scalar(0);
      for (int p = 0; p < active; ++p) {
        const Scalar d = std::sqrt(ev.h(p, p) * std::max(ev.cost, std::numeric_limits<Scalar>::min()));
        if (d > Scalar(0)) gmax = std::max(gmax, std::abs(ev.g(p)) / d);
      }
      if (gmax <= options.gradient_tolerance) {
        term = Termination::GradientTolerance;
        break;
      }
    }
    if (it >= options.max_iterations) {
      term = Termination::MaxIterations;
      break;
    }
    bool accepted = false, converged = false;
    const Scalar variance = ev.cost / dof;
    for (int tries = 0; tries < 40 && !accepted; ++tries) {
      Normal a = ev.h;
      const Scalar floor = eps * ev.h.diagonal().maxCoeff();
      for (int p = 0; p < active; ++p) a(p, p) += mu * std::max(ev.h(p, p), floor);
      const SmallLdlt<Scalar> ldlt(a);
      const Step step = -ldlt.solve(ev.g);
      if (ldlt.info() != Eigen::Success || !step.allFinite()) {
        mu *= Scalar(10);
        if (mu > Scalar(1e16)) break;
        continue;
      }
      const Scalar step_sd =
          variance > Scalar(0) ? std::sqrt(std::max(Scalar(0), step.dot(ev.h * step)) / variance)
                               : Scalar(0);
      if (options.step_test == StepTest::Proposed && step_sd <= options.step_tolerance &&
          mu <= Scalar(1e-2)) {  // an undamped step
        converged = true;
        break;
      }
      typename Problem::State trial = problem.plus(x, step);
      auto ev2 = problem.evaluate(trial);
      if (ev2.valid && ev2.cost < ev.cost && problem.accept(trial, ev2, ev)) {
        const Scalar decrease = (ev.cost - ev2.cost) / ev.cost;
        if (options.damping == Damping::Nielsen) {
          // Gain ratio against the Gauss-Newton model's decrease -2 g'd - d'hd.
          const Scalar predicted = -Scalar(2) * ev.g.dot(step) - step.dot(ev.h * step);
          const Scalar gain = predicted > Scalar(0) ? (ev.cost - ev2.cost) / predicted : Scalar(1);
          const Scalar c = Scalar(2) * gain - Scalar(1);
          mu = std::max(mu * std::max(Scalar(1) / Scalar(3), Scalar(1) - c * c * c), Scalar(1e-12));
          nu = Scalar(2);
        } else {
          mu = std::max(mu / Scalar(10), Scalar(1e-12));
        }
        x = trial;
        ev = ev2;
        accepted = true;
        ++it;
        if (options.step_test == StepTest::Taken && step_sd <= options.step_tolerance)
          term = Termination::StepTolerance;
        else if (decrease <= options.cost_tolerance)
          term = Termination::CostTolerance;
      } else {
        if (options.damping == Damping::Nielsen) {
          mu *= nu;
          nu *= Scalar(2);
        } else {
          mu *= Scalar(10);
        }
        if (mu > Scalar(1e16)) break;
      }
    }
    if (converged) {
      term = Termination::StepTolerance;
      break;
    }
    if (!accepted) {
      term = Termination::NoDescent;
      break;
    }
    if (term == Termination::StepTolerance || term == Termination::CostTolerance) break;
    term = Termination::MaxIterations;
  }
  s.iterations = it;
  s.termination = term;
  s.final_cost = ev.cost;
  return s;
}

/// H^-1 through the Jacobi-scaled (equilibrated) matrix S = D^-1/2 H D^-1/2, D = diag(H),
/// factored by LDLT: what the covariance sites of refine.hpp and joint.hpp share.
template <typename Scalar, int P>
struct EquilibratedInverse {
  /// diag(H) positive and finite, and S factored (LDLT met no non-finite entry).
  bool factored = false;
  bool positive = false;           ///< S positive semi-definite (LDLT::isPositive())
  Scalar pivot_ratio = Scalar(0);  ///< smallest over largest pivot of S (0 when not factored)
  /// D^-1/2 S^-1 D^-1/2 when factored, else zero (its pivots unchecked: see pivot_ratio).
  Eigen::Matrix<Scalar, P, P> inverse = Eigen::Matrix<Scalar, P, P>::Zero();
};

/// The equilibrated inverse of the symmetric P x P `h` (EquilibratedInverse). No allocation.
template <typename Scalar, int P>
EquilibratedInverse<Scalar, P> equilibrated_inverse(const Eigen::Matrix<Scalar, P, P>& h) noexcept {
  using Vector = Eigen::Matrix<Scalar, P, 1>;
  using Matrix = Eigen::Matrix<Scalar, P, P>;
  EquilibratedInverse<Scalar, P> out;
  const Vector d = h.diagonal();
  if (!(d.minCoeff() > Scalar(0)) || !d.allFinite()) return out;
  const Vector dinv = d.cwiseSqrt().cwiseInverse();
  const Matrix scaled = dinv.asDiagonal() * h * dinv.asDiagonal();
  const SmallLdlt<Scalar> ldlt(scaled);
  const Vector piv = ldlt.template vectorD<P>();
  out.pivot_ratio = piv.maxCoeff() > Scalar(0) ? piv.minCoeff() / piv.maxCoeff() : Scalar(0);
  out.factored = ldlt.info() == Eigen::Success;
  out.positive = ldlt.isPositive();
  if (out.factored) out.inverse = dinv.asDiagonal() * ldlt.solve(Matrix::Identity()) * dinv.asDiagonal();
  return out;
}

}  // namespace magcal::detail
