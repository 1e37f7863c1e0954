// magcal: maximum-likelihood refinement of a calibration, for every model (model::Sphere,
// model::Axis, model::Full; 2-D and 3-D), with the parameters' covariance and robust losses.
//
// What it minimises. The measurement model is h_k = A R u_k + b + n_k (models/tags.hpp), n_k
// white with standard deviation sigma per axis, u_k the unknown field direction. With
// e_k = W (h_k - b), W = A^-1, the residual
//     r_k = (|e_k| - R) / |n_k|,     n_k = W' e_k / |e_k|,
// is, to first order in the noise, the distance from h_k to the ellipsoid {A R u + b} along its
// normal, in the sensor's own unit: only the noise normal to the surface moves it, and its
// variance is sigma^2. Least squares on r_k is therefore the maximum-likelihood estimate with
// the directions profiled out, and its Gauss-Newton information J'J / sigma^2 is the Fisher
// information of crlb.hpp (whose g_k / |n_k| is r_k's gradient at the truth). The residual
// |W (h - b)| - R in calibrated units, unweighted, is not: with R fixed, a full W then shrinks
// a poorly covered direction to lower the cost (far off in heading on a poorly covered
// recording), which the division by |n_k| prevents.
//
// Parameters theta = [b; distortion of A] in the layout of models/tags.hpp (A = sum theta_p E_p,
// models/parameters.hpp), R fixed at the start's field strength. When the start estimated R, the
// result is renormalised to det(A) = 1 as the two-step does (A R u is unchanged by A c, R / c),
// and so is its covariance (to first order).
//
// Jacobian (exact, for every model; tested against finite differences). With m = |e|,
// e^ = e / m, n = W' e^, nu = |n|, rho = m - R, t = W n, q = W' (t - (t . e^) e^) / m, and
// beta_p(x, y) = x' E_p y:
//     dr/db     = ( -n + (rho / nu^2) q ) / nu,
//     dr/dA_p   = ( -beta_p(n, e) + (rho / nu^2) (beta_p(t, n) + beta_p(q, e)) ) / nu.
// (dm = -n' db - beta_p(n, e) dA_p; the rho terms are the derivative of 1 / nu.)
//
// Solver: detail/lm.hpp's Levenberg-Marquardt with Nielsen's damping update; a step is kept only
// when the cost falls, so the result is never worse (in this cost) than its start. Termination
// on the scaled gradient (max_p |g_p| / sqrt(H_pp cost)), on the next step measured in its own
// standard deviations (sqrt(d' H d / (cost / (N - P))), checked before the step is evaluated,
// so the endgame costs no pass over the samples), on the relative decrease of the cost, when no
// damped step lowers the cost (a minimum to working precision), or at the iteration limit
// (Status::NotConverged, the best estimate kept). Fixed-size state; the samples are a view the
// caller owns; nothing in refine() allocates (with RefineOptions::threads 1, the default).
//
// Robust losses (refine_summary.hpp: Huber, Cauchy) are iteratively reweighted: each Gauss-Newton
// system uses the weights w_k = psi(r_k) / r_k at the current estimate, and the cost that decides
// a step is the loss itself. The scale s is 1.4826 times the median |r_k| at the start (the MAD
// of a zero-mean residual, found in three passes by histogram, no storage) unless given. A
// spike moves the two-step start without limit, so robust_two_step() first refits the linear
// step with Cauchy weights from the start's residuals (a few passes of the streaming
// accumulator), and refined_fit() uses it whenever a loss is asked for.
//
// Second start. Where the motion barely determines the calibration, the likelihood has minima
// far apart with nearly equal cost, and the two-step can start the refinement in a far one: on
// narrow caps about a sensor axis at a few per cent noise (the benchmark's refine table) some
// refined fits end many times the CRLB away with scale factors far from the truth, or do not
// converge, while refined from the truth the same samples give minima near it with a cost as
// low or lower. So when the first result is not Ok, or its hard iron's 1-sigma exceeds
// restart_sigma (0.1) times the field strength (the calibration is poorly determined anyway),
// the refinement runs again from the sphere model's two-step fit (offset and common scale; the
// reweighted robust fit when a loss is set, and the first run's robust scale so the costs
// compare) and the result of lower cost is kept if it is no less determined (hard-iron sigma no
// larger: on such a cap the full model's likelihood also falls, slowly, along ever larger
// ellipsoids, and a start can run off to a hard iron far beyond the bound), never one above the
// given start's cost. On those cells the second start brings the refined error to that of a fit
// refined from the truth; a well-determined fit never pays for it.
//
// Covariance at the solution: plain loss, sigma^2 (J'J)^-1 with sigma^2 = cost / (N - P);
// robust loss, the M-estimator's [sum psi^2 / (N - P)] / [mean psi']^2 (J'J)^-1 (Huber, Robust
// Statistics, 1981, sec. 7.6), psi the loss's influence function. Tested against the Monte Carlo
// spread of the estimates (tests/test_refine.cpp).
#pragma once

#include "magcal/core/option_check.hpp"
#include "magcal/core/options.hpp"
#include "magcal/core/reason.hpp"
#include "magcal/core/refine_summary.hpp"
#include "magcal/core/status.hpp"
#include "magcal/detail/lm.hpp"
#include "magcal/detail/robust.hpp"
#include "magcal/detail/small_dense.hpp"
#include "magcal/fit/fit_result.hpp"
#include "magcal/fit/two_step.hpp"
#include "magcal/fit/two_step_accumulator.hpp"
#include "magcal/models/parameters.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/LU>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

// std::thread for RefineOptions::threads where the platform has it (MAGCAL_THREADS 0 turns it off:
// every evaluation then runs on the calling thread, as it does for threads = 1). Not without
// exceptions: a thread that cannot be started would then abort instead of being caught.
// It follows each translation unit's flags: compile every unit that includes this header with
// exceptions alike (or set MAGCAL_THREADS), or the same inline functions differ between them.
#ifndef MAGCAL_THREADS
#if !defined(__cpp_exceptions) && !defined(_CPPUNWIND)
#define MAGCAL_THREADS 0
#elif defined(__GLIBCXX__) && !defined(_GLIBCXX_HAS_GTHREADS)
#define MAGCAL_THREADS 0
#elif defined(_LIBCPP_HAS_NO_THREADS)
#define MAGCAL_THREADS 0
#elif defined(_LIBCPP_HAS_THREADS) && !_LIBCPP_HAS_THREADS
#define MAGCAL_THREADS 0
#elif __has_include(<thread>)
#define MAGCAL_THREADS 1
#else
#define MAGCAL_THREADS 0
#endif
#endif
#if MAGCAL_THREADS
#include <thread>
#endif

namespace magcal {

/// A Gaussian prior on the calibration (header comment, "Prior"): independent terms on each
/// hard-iron component about 0, each diagonal entry of A about 1 (the sphere model's common
/// scale s too) and each off-diagonal entry of A about 0 (full model). Off unless `enabled`;
/// physical() gives the defaults of docs/theory/refinement.md switched on.
template <typename Scalar>
struct RefinePrior {
  bool enabled = false;
  /// Standard deviation of each b_i, in field strengths R (> 0).
  Scalar hard_iron = Scalar(2);
  /// Standard deviation of each diagonal entry of A about 1 (> 0).
  Scalar scale = Scalar(0.1);
  /// Standard deviation of each off-diagonal entry of A about 0 (> 0).
  Scalar cross = Scalar(0.1);
  /// The noise variance per axis that scales the prior's terms against the samples' squared
  /// residuals (data's unit squared, >= 0); 0 estimates it from the residuals (header comment).
  Scalar noise_variance = Scalar(0);

  static RefinePrior physical() noexcept {
    RefinePrior p;
    p.enabled = true;
    return p;
  }
};

/// Options of refine(), in the manner of a small nonlinear least-squares solver.
template <typename Scalar>
struct RefineOptions {
  /// Iterations that may lower the cost (>= 1).
  int max_iterations = 200;
  /// Stop when a step lowers the cost by less than this fraction of it.
  Scalar cost_tolerance = Scalar(16) * std::numeric_limits<Scalar>::epsilon();
  /// Stop when the next Gauss-Newton step is smaller than this many of its own standard
  /// deviations (sqrt(d' J'J d) / sigma): the estimate is then that close to the minimum, in
  /// units of its own uncertainty. 1e-3 in double, 0.034 in float (100 sqrt(epsilon)).
  Scalar step_tolerance = std::max(Scalar(1e-3), Scalar(100) * std::sqrt(std::numeric_limits<Scalar>::epsilon()));
  /// Stop when max_p |g_p| / sqrt(H_pp cost) (the largest cosine between the residuals and a
  /// column of the Jacobian) falls below this.
  Scalar gradient_tolerance = Scalar(0.01) * std::sqrt(std::numeric_limits<Scalar>::epsilon());
  /// Initial Marquardt damping, relative to the diagonal of J'J (> 0).
  Scalar initial_damping = Scalar(1e-4);
  Loss loss = Loss::None;
  /// Robust scale s (data's unit, >= 0); 0 takes 1.4826 x the median |residual| at the start.
  Scalar loss_scale = Scalar(0);
  /// Reweighted two-step fits of refined_fit()'s robust start when a loss is used (>= 0).
  int robust_start_iterations = 4;
  /// Second start (axis and full models): when the refinement from the given start ends not
  /// Ok, without a covariance, or with a hard-iron 1-sigma (the norm of hard_iron_sigma()) above
  /// restart_sigma times the field strength, it is refined again from the sphere model's
  /// two-step fit (offset and common scale; robust when a loss is set), and the lower cost kept
  /// if its hard-iron sigma is no larger (header comment). >= 0; infinity never restarts, 0 always does (unless the sphere model
  /// cannot be fitted, or a robust first run has no scale to compare the costs at).
  Scalar restart_sigma = Scalar(0.1);
  /// The prior of the maximum a posteriori refinement; off (maximum likelihood) by default.
  RefinePrior<Scalar> prior;
  /// Threads for the sums over the samples (cost, J'J, J'r) at each evaluation (>= 0; 0: the
  /// machine's hardware threads, std::thread::hardware_concurrency(), which does not see CPU
  /// affinity or a container's limit; at most 32). Each gets a contiguous part of at least
  /// 16,384 samples, so smaller sets run on the calling thread alone; the parts' sums are added
  /// in order: the same bits for the same number of parts, and against one thread a difference
  /// of rounding (which can still tip a decision made at a threshold, such as the iteration
  /// that stops or a model choice between nearly equal costs). 1 (the default) starts no thread
  /// and allocates nothing; without thread support (MAGCAL_THREADS 0) every value acts as 1.
  int threads = 1;

  /// The defaults with the physical prior on (auto_fit()'s and the CLI's).
  static RefineOptions maximum_a_posteriori() noexcept {
    RefineOptions o;
    o.prior = RefinePrior<Scalar>::physical();
    return o;
  }
};

/// The prior chi-square above which refine() tries its second start (header comment).
template <typename Scalar>
inline constexpr Scalar kPriorRestartChi2 = Scalar(25);

/// The first RefineOptions out of range (index -1: none), from the table of their checks.
template <typename Scalar>
InvalidOption<Scalar> invalid_option(const RefineOptions<Scalar>& options) noexcept {
  using O = RefineOptions<Scalar>;
  using detail::at_least_one;
  using detail::finite_non_negative;
  using detail::finite_positive;
  static constexpr OptionCheck<O, Scalar> table[] = {
      {"max_iterations", at_least_one<O, Scalar, &O::max_iterations>},
      {"cost_tolerance", finite_non_negative<O, Scalar, &O::cost_tolerance>},
      {"step_tolerance", finite_non_negative<O, Scalar, &O::step_tolerance>},
      {"gradient_tolerance", finite_non_negative<O, Scalar, &O::gradient_tolerance>},
      {"initial_damping", finite_positive<O, Scalar, &O::initial_damping>},
      {"loss_scale", finite_non_negative<O, Scalar, &O::loss_scale>},
      {"loss",
       [](const O& o, Scalar& v) noexcept {
         v = Scalar(static_cast<int>(o.loss));
         return o.loss == Loss::None || o.loss == Loss::Huber || o.loss == Loss::Cauchy;
       }},
      {"robust_start_iterations",
       [](const O& o, Scalar& v) noexcept {
         return (v = Scalar(o.robust_start_iterations)) >= Scalar(0);
       }},
      {"threads", [](const O& o, Scalar& v) noexcept { return (v = Scalar(o.threads)) >= Scalar(0); }},
      // NaN fails, infinity does not (it turns the second start off).
      {"restart_sigma",
       [](const O& o, Scalar& v) noexcept { return (v = o.restart_sigma) >= Scalar(0); }},
      {"prior.hard_iron",
       [](const O& o, Scalar& v) noexcept {
         return detail::finite_above(v = o.prior.hard_iron, Scalar(0)) || !o.prior.enabled;
       }},
      {"prior.scale",
       [](const O& o, Scalar& v) noexcept {
         return detail::finite_above(v = o.prior.scale, Scalar(0)) || !o.prior.enabled;
       }},
      {"prior.cross",
       [](const O& o, Scalar& v) noexcept {
         return detail::finite_above(v = o.prior.cross, Scalar(0)) || !o.prior.enabled;
       }},
      {"prior.noise_variance",
       [](const O& o, Scalar& v) noexcept {
         return detail::finite_at_least(v = o.prior.noise_variance, Scalar(0)) || !o.prior.enabled;
       }},
  };
  return first_invalid_option(table, options);
}

namespace detail {

/// Tuning constants of the losses, in units of the scale (95 % Gaussian efficiency).
template <typename Scalar>
constexpr Scalar loss_constant(Loss l) noexcept {
  return l == Loss::Huber ? Scalar(1.345) : Scalar(2.3849);
}

/// rho(r) (the cost term), w = psi(r) / r (the IRLS weight) and psi'(r), for a threshold c s
/// (`cs`; ignored for Loss::None). rho is normalised so that it is r^2 near zero.
template <typename Scalar>
struct LossTerms {
  Scalar rho, weight, dpsi;
};

template <typename Scalar>
LossTerms<Scalar> loss_terms(Loss loss, Scalar r, Scalar cs) noexcept {
  const Scalar a = std::abs(r);
  switch (loss) {
    case Loss::Huber:
      if (a <= cs) return {r * r, Scalar(1), Scalar(1)};
      return {Scalar(2) * cs * a - cs * cs, cs / a, Scalar(0)};
    case Loss::Cauchy: {
      const Scalar u2 = (r / cs) * (r / cs);
      const Scalar w = Scalar(1) / (Scalar(1) + u2);
      return {cs * cs * std::log1p(u2), w, (Scalar(1) - u2) * w * w};
    }
    case Loss::None: break;
  }
  return {r * r, Scalar(1), Scalar(1)};
}

/// The refinement's residuals and their Jacobian over a sample view.
template <typename Model, typename Scalar, int Dim>
struct Refinement {
  using Par = Parameters<Model, Scalar, Dim>;
  static constexpr int P = Par::P;
  static constexpr int Q = Par::Q;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Matrix = Eigen::Matrix<Scalar, Dim, Dim>;
  using Theta = typename Par::Theta;
  using PMatrix = Eigen::Matrix<Scalar, P, P>;
  using Samples = Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>;

  /// The correction W = A^-1 of theta, or false when A is not positive definite.
  static bool correction(const Theta& theta, Matrix& w) noexcept {
    const Matrix a = Par::distortion(theta);
    Eigen::LLT<Matrix> llt(a);
    if (llt.info() != Eigen::Success || !(llt.matrixLLT().diagonal().minCoeff() > Scalar(0)))
      return false;
    w = llt.solve(Matrix::Identity());
    if constexpr (!std::is_same_v<Model, model::Full>) {
      // Sphere and Axis: W is exactly diagonal.
      const Vector d = w.diagonal();
      w = d.asDiagonal();
    } else {
      w = (Scalar(0.5) * (w + w.transpose())).eval();
    }
    return w.allFinite();
  }

  /// W v for the symmetric W of correction(): the diagonal's product for Sphere and Axis (the
  /// same values as the full product, without its zeros).
  static Vector mul(const Matrix& w, const Vector& v) noexcept {
    if constexpr (std::is_same_v<Model, model::Full>) return w * v;
    else return w.diagonal().cwiseProduct(v);
  }

  /// r and, when `jac`, dr/dtheta for one sample; false when the residual is undefined
  /// (the calibrated reading is zero or not finite).
  static bool residual(const Vector& h, const Vector& b, const Matrix& w, Scalar field, Scalar& r,
                       Theta* jac) noexcept {
    if (!h.allFinite()) return false;
    const Vector e = mul(w, h - b);
    const Scalar m = e.norm();
    if (!(m > Scalar(0)) || !std::isfinite(m)) return false;
    // Two divisions, the rest products by their reciprocals (a vector divided by a scalar is
    // a division per element: 17 of them for the full model's Jacobian, most of its time).
    const Scalar inv_m = Scalar(1) / m;
    const Vector eh = e * inv_m;
    const Vector n = mul(w, eh);  // W' e^ (W is symmetric)
    const Scalar nu2 = n.squaredNorm();
    if (!(nu2 > Scalar(0))) return false;
    const Scalar inv_nu = Scalar(1) / std::sqrt(nu2);
    const Scalar rho = m - field;
    r = rho * inv_nu;
    if (jac) {
      const Vector t = mul(w, n);
      const Vector q = mul(w, t - t.dot(eh) * eh) * inv_m;
      const Scalar c = r * inv_nu;  // rho / nu^2
      jac->template head<Dim>() = (c * q - n) * inv_nu;
      jac->template tail<Q>() =
          (c * (Par::forms(t, n) + Par::forms(q, e)) - Par::forms(n, e)) * inv_nu;
    }
    return std::isfinite(r);
  }

  struct Eval {
    bool valid = false;        // A positive definite, every sum finite
    Scalar cost = Scalar(0);   // sum of rho(r)
    PMatrix h = PMatrix::Zero();   // sum w j j'
    Theta g = Theta::Zero();       // sum w r j
    PMatrix h0 = PMatrix::Zero();  // sum j j' (covariance)
    Scalar psi2 = Scalar(0), dpsi = Scalar(0);
    Scalar prior_cost = Scalar(0);  // the prior's part of cost (RefineProblem)
    std::int64_t used = 0, outliers = 0;
  };

  /// SIMD lanes of the evaluation: one sample per lane (Eigen's packet width; 1 without SIMD).
  static constexpr int L = Eigen::internal::packet_traits<Scalar>::size;
  /// Samples per chunk: the Jacobians of a chunk are formed a lane group at a time and the
  /// normal equations updated from them at once.
  static constexpr int B = L > 32 ? L : 32;
  using Lane = Eigen::Array<Scalar, L, 1>;

  /// The cost (and, when `jac`, the normal equations) at theta.
  ///
  /// Vectorised across samples: a chunk of B samples is centred and transposed (one contiguous
  /// row per axis), the residuals and Jacobians are formed L samples at a time in SIMD lanes
  /// (the same operations as residual(), so the same values to rounding: the sums run in
  /// another order, and FMA contraction may differ), the samples residual() would
  /// reject are marked, and J J' and J' r of the chunk are dot products of contiguous rows.
  /// Faster per sample than residual() with a rank-one update each. Stack: about (2 P + Dim + 3) B
  /// scalars per part (6 kB for the full model in double); with more than one part, also the
  /// parts' sums on the caller's stack (32 Evals, about 45 kB for the full model in double).
  static Eval evaluate(const Eigen::Ref<const Samples>& samples, const Theta& theta, Scalar field,
                       Loss loss, Scalar cs, bool jac, int threads = 1) noexcept {
    Eval out;
    Matrix w;
    if (!correction(theta, w)) return out;
    const Vector b = theta.template head<Dim>();
    const bool robust = loss != Loss::None && cs > Scalar(0);
    const Eigen::Index n = samples.cols();
    const int parts = evaluation_parts(n, threads);
    if (parts <= 1) {
      accumulate(samples, 0, n, w, b, field, robust ? loss : Loss::None, cs, jac, out);
    } else {
      evaluate_parts(samples, parts, w, b, field, robust ? loss : Loss::None, cs, jac, out);
    }
    if (jac) {
      // Exactly symmetric (the dot products round sum (w j_a) j_b and sum (w j_b) j_a apart).
      out.h = out.h.template selfadjointView<Eigen::Lower>();
      if (robust) out.h0 = out.h0.template selfadjointView<Eigen::Lower>();
      else out.h0 = out.h;
      if (!robust) out.dpsi = Scalar(out.used);
    }
    out.valid = std::isfinite(out.cost) && (!jac || (out.h.allFinite() && out.g.allFinite()));
    return out;
  }

  /// The number of contiguous parts evaluate() splits N samples into for `threads` threads
  /// (0: the machine's): one without thread support, and none smaller than kSamplesPerThread
  /// (below it, starting a thread costs more than the part's evaluation saves).
  static int evaluation_parts(Eigen::Index n, int threads) noexcept {
#if MAGCAL_THREADS
    const Eigen::Index most = n / kSamplesPerThread;
    if (most < 2 || threads == 1) return 1;  // before asking the system for its thread count
    if (threads == 0) {
      static const int hardware = static_cast<int>(std::thread::hardware_concurrency());
      threads = hardware;
    }
    return static_cast<int>(std::max<Eigen::Index>(1, std::min<Eigen::Index>(
        std::min(threads, kMaxThreads), most)));
#else
    (void)n;
    (void)threads;
    return 1;
#endif
  }
  static constexpr Eigen::Index kSamplesPerThread = 16384;
  static constexpr int kMaxThreads = 32;

 private:
  /// Samples first .. last - 1 added to the sums of `out` (lower triangle of h and h0 only),
  /// in chunks of B.
  static void accumulate(const Eigen::Ref<const Samples>& samples, Eigen::Index first_sample,
                         Eigen::Index last_sample, const Matrix& w, const Vector& b, Scalar field,
                         Loss l, Scalar cs, bool jac, Eval& out) noexcept {
    const bool robust = l != Loss::None;
    const Scalar outlier_at = robust ? Scalar(3) * cs / loss_constant<Scalar>(l) : Scalar(0);
    Eigen::Array<Scalar, B, Dim> xt;                    // the chunk, centred, transposed
    Eigen::Matrix<Scalar, P, B, Eigen::RowMajor> jb;    // its Jacobians, a row per parameter
    Eigen::Matrix<Scalar, P, B, Eigen::RowMajor> wjb;   // weighted (robust only)
    Eigen::Array<Scalar, B, 1> rb, wr, ok;              // residuals, weight x residual, valid
    for (Eigen::Index first = first_sample; first < last_sample; first += B) {
      const int nb = static_cast<int>(std::min<Eigen::Index>(B, last_sample - first));
      const int ng = (nb + L - 1) / L * L;  // whole lane groups
      for (int k = 0; k < nb; ++k)
        for (int d = 0; d < Dim; ++d) xt(k, d) = samples(d, first + k) - b(d);
      for (int k = nb; k < ng; ++k) xt.row(k).setZero();  // marked invalid below
      for (int g = 0; g < ng; g += L) lanes(xt, g, w, field, jac, rb, ok, jb);
      for (int k = nb; k < ng; ++k) ok(k) = Scalar(0);
      // Per sample, in order: the loss, the cost, the counts.
      for (int k = 0; k < ng; ++k) {
        if (!(ok(k) > Scalar(0))) {
          rb(k) = Scalar(0);
          wr(k) = Scalar(0);
          if (jac) {
            jb.col(k).setZero();
            if (robust) wjb.col(k).setZero();
          }
          continue;
        }
        const Scalar r = rb(k);
        const LossTerms<Scalar> lt = loss_terms(l, r, cs);
        out.cost += lt.rho;
        ++out.used;
        if (robust && std::abs(r) > outlier_at) ++out.outliers;
        wr(k) = lt.weight * r;
        if (jac && robust) {
          wjb.col(k) = lt.weight * jb.col(k);
          out.psi2 += wr(k) * wr(k);
          out.dpsi += lt.dpsi;
        }
      }
      if (!jac) continue;
      if (!robust) out.psi2 += (wr.head(ng) * wr.head(ng)).sum();  // psi' = 1: dpsi is `used`
      // The lower triangle of J W J' (symmetrised at the end) and J' W r.
      for (int a = 0; a < P; ++a) {
        out.g(a) += jb.row(a).head(ng).dot(wr.head(ng).matrix().transpose());
        for (int c = 0; c <= a; ++c) {
          if (robust) {
            out.h(a, c) += wjb.row(a).head(ng).dot(jb.row(c).head(ng));
            out.h0(a, c) += jb.row(a).head(ng).dot(jb.row(c).head(ng));
          } else {
            out.h(a, c) += jb.row(a).head(ng).dot(jb.row(c).head(ng));
          }
        }
      }
    }
  }

#if MAGCAL_THREADS
  /// accumulate() over `parts` contiguous ranges (whole chunks of B), all but the first on
  /// threads of their own, the sums added in range order: the same result for the same number
  /// of parts. A thread that cannot be started leaves its range to this one.
  static void evaluate_parts(const Eigen::Ref<const Samples>& samples, int parts, const Matrix& w,
                             const Vector& b, Scalar field, Loss l, Scalar cs, bool jac,
                             Eval& out) noexcept {
    const Eigen::Index n = samples.cols();
    const Eigen::Index chunks = (n + B - 1) / B;
    auto begin = [&](int part) { return std::min<Eigen::Index>(n, chunks * part / parts * B); };
    std::array<Eval, kMaxThreads> partial;
    std::array<std::thread, kMaxThreads> pool;
    std::array<bool, kMaxThreads> started{};
    for (int part = 1; part < parts; ++part) {
      try {
        pool[std::size_t(part)] = std::thread([&, part] {
          accumulate(samples, begin(part), begin(part + 1), w, b, field, l, cs, jac,
                     partial[std::size_t(part)]);
        });
        started[std::size_t(part)] = true;
      } catch (...) {
        started[std::size_t(part)] = false;
      }
    }
    accumulate(samples, begin(0), begin(1), w, b, field, l, cs, jac, partial[0]);
    for (int part = 1; part < parts; ++part) {
      if (started[std::size_t(part)]) pool[std::size_t(part)].join();
      else accumulate(samples, begin(part), begin(part + 1), w, b, field, l, cs, jac,
                      partial[std::size_t(part)]);
    }
    out = partial[0];
    for (int part = 1; part < parts; ++part) {
      const Eval& p = partial[std::size_t(part)];
      out.cost += p.cost;
      out.h += p.h;
      out.g += p.g;
      out.h0 += p.h0;
      out.psi2 += p.psi2;
      out.dpsi += p.dpsi;
      out.used += p.used;
      out.outliers += p.outliers;
    }
  }
#else
  static void evaluate_parts(const Eigen::Ref<const Samples>& samples, int, const Matrix& w,
                             const Vector& b, Scalar field, Loss l, Scalar cs, bool jac,
                             Eval& out) noexcept {
    accumulate(samples, 0, samples.cols(), w, b, field, l, cs, jac, out);
  }
#endif

  /// residual() for the L samples in rows g .. g + L - 1 of the centred chunk `xt`: r into
  /// `rb`, 1 into `ok` where residual() would return true (else 0), and, when `jac`, the
  /// Jacobians into the columns of `jb`.
  template <typename Xt, typename Rb, typename Jb>
  EIGEN_ALWAYS_INLINE static void lanes(const Xt& xt, int g, const Matrix& w, Scalar field, bool jac,
                                        Rb& rb, Rb& ok, Jb& jb) noexcept {
    using V = std::array<Lane, Dim>;
    auto mul_lanes = [&](const V& v) {
      V o;
      for (int i = 0; i < Dim; ++i) {
        if constexpr (std::is_same_v<Model, model::Full>) {
          o[i] = w(i, 0) * v[0];
          for (int c = 1; c < Dim; ++c) o[i] += w(i, c) * v[c];
        } else {
          o[i] = w(i, i) * v[i];
        }
      }
      return o;
    };
    auto dot_lanes = [](const V& x, const V& y) {
      Lane d = x[0] * y[0];
      for (int i = 1; i < Dim; ++i) d += x[i] * y[i];
      return d;
    };
    V x;
    for (int d = 0; d < Dim; ++d) x[d] = xt.col(d).template segment<L>(g);
    Lane finite = Lane::Ones();
    for (int d = 0; d < Dim; ++d) finite = ((x[d] - x[d]) == Lane::Zero()).select(finite, Lane::Zero());
    const V e = mul_lanes(x);
    const Lane m = dot_lanes(e, e).sqrt();
    const Lane inv_m = Lane::Ones() / m;
    V eh;
    for (int i = 0; i < Dim; ++i) eh[i] = e[i] * inv_m;
    const V nv = mul_lanes(eh);
    const Lane nu2 = dot_lanes(nv, nv);
    const Lane inv_nu = Lane::Ones() / nu2.sqrt();
    const Lane rho = m - field;
    const Lane r = rho * inv_nu;
    rb.template segment<L>(g) = r;
    const auto valid = (finite > Scalar(0)) && (m > Scalar(0)) && ((m - m) == Scalar(0)) &&
                       (nu2 > Scalar(0)) && ((r - r) == Scalar(0));
    ok.template segment<L>(g) = valid.select(Lane::Ones(), Lane::Zero());
    if (!jac) return;
    const V t = mul_lanes(nv);
    const Lane te = dot_lanes(t, eh);
    V u;
    for (int i = 0; i < Dim; ++i) u[i] = t[i] - te * eh[i];
    V q = mul_lanes(u);
    for (int i = 0; i < Dim; ++i) q[i] = q[i] * inv_m;
    const Lane c = r * inv_nu;  // rho / nu^2
    for (int i = 0; i < Dim; ++i)
      jb.row(i).template segment<L>(g) = ((c * q[i] - nv[i]) * inv_nu).matrix().transpose();
    std::array<Lane, Q> f1, f2, f3;
    Par::forms_into(t, nv, f1);
    Par::forms_into(q, e, f2);
    Par::forms_into(nv, e, f3);
    for (int p = 0; p < Q; ++p)
      jb.row(Dim + p).template segment<L>(g) = ((c * (f1[p] + f2[p]) - f3[p]) * inv_nu).matrix().transpose();
  }
};

/// A view of Dim x N samples in a non-deduced context (Scalar and Dim come from the start).
template <typename Scalar, int Dim>
struct SamplesView {
  using type = Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>;
};

}  // namespace detail

template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> robust_two_step(
    const typename detail::SamplesView<Scalar, Dim>::type& samples,
    const FitResult<Scalar, Dim, Model>& start, const TwoStepOptions<Scalar>& options,
    int iterations);

namespace detail {

/// The refinement as lm_minimise() sees it: theta, and the samples' normal equations at it.
template <typename Model, typename Scalar, int Dim>
struct RefineProblem {
  using R = Refinement<Model, Scalar, Dim>;
  using State = typename R::Theta;
  using Eval = typename R::Eval;
  const typename SamplesView<Scalar, Dim>::type& samples;
  Scalar field;  // R, data's unit
  Loss loss;
  Scalar cs;     // the loss's threshold c s (0: plain least squares)
  int threads = 1;  // RefineOptions::threads
  // The prior's terms: lambda / sd_p^2 per parameter (zero: none) about x0 (header comment).
  State precision = State::Zero();
  State x0 = State::Zero();

  /// The samples' cost and normal equations, plus the prior's: sum_p precision_p (theta_p -
  /// x0_p)^2 in the cost, precision on the diagonal of h, precision (theta - x0) in g. h0 stays
  /// the samples' own.
  Eval evaluate(const State& theta) const noexcept {
    return with_prior(R::evaluate(samples, theta, field, loss, cs, true, threads), theta);
  }
  /// The prior's terms added to `ev`, the samples' own evaluation at theta.
  Eval with_prior(Eval ev, const State& theta) const noexcept {
    const State d = theta - x0;
    ev.prior_cost = precision.dot(d.cwiseProduct(d));
    ev.cost += ev.prior_cost;
    ev.h.diagonal() += precision;
    ev.g += precision.cwiseProduct(d);
    return ev;
  }
  static State plus(const State& theta, const State& step) noexcept { return theta + step; }
  /// The same samples took part (a changed set changes the cost's meaning).
  static bool accept(State&, const Eval& trial, const Eval& current) noexcept {
    return trial.used == current.used;
  }
};

/// The robust scale s of refine_once() (data's unit): options.loss_scale when > 0, else 1.4826
/// times the median |r_k| at theta (0 when theta's A is not positive definite).
template <typename Model, typename Scalar, int Dim>
Scalar refine_loss_scale(const typename SamplesView<Scalar, Dim>::type& samples,
                         const typename Refinement<Model, Scalar, Dim>::Theta& theta, Scalar field,
                         const RefineOptions<Scalar>& options) noexcept {
  using R = Refinement<Model, Scalar, Dim>;
  Scalar scale = options.loss_scale;
  if (!(scale > Scalar(0))) {
    typename R::Matrix w;
    if (R::correction(theta, w)) {
      const typename R::Vector b = theta.template head<Dim>();
      scale = Scalar(1.4826) *
              detail::median_abs<Scalar>(samples.cols(), [&](Eigen::Index k, Scalar& v) {
                return R::residual(samples.col(k), b, w, field, v, nullptr);
              });
    }
  }
  return scale;
}

/// The covariance of theta at the solution (header comment) and what decided it.
template <typename Scalar, int P>
struct RefineCovariance {
  Eigen::Matrix<Scalar, P, P> cov = Eigen::Matrix<Scalar, P, P>::Zero();  ///< zero when singular
  /// The samples' part alone (equal to cov without a prior; zero when data_singular).
  Eigen::Matrix<Scalar, P, P> data_cov = Eigen::Matrix<Scalar, P, P>::Zero();
  Scalar variance = Scalar(0);     ///< the noise variance it is scaled by (data's unit squared)
  Scalar pivot_ratio = Scalar(0);  ///< of the equilibrated information's LDLT
  bool singular = true;
  bool data_singular = true;
  Scalar prior_share = Scalar(0);  ///< RefineSummary::prior_share
};

/// sigma^2 (J'J)^-1 (plain loss) or its M-estimator equivalent (robust loss; header comment) at
/// the evaluation `ev`; singular when the equilibrated J'J's pivots are not resolvable. With a
/// prior (`prior_information`: 1 / sd_p^2 per parameter, zero where none), the posterior's
/// (J'J / sigma^2 + diag(prior_information))^-1, and the samples' part beside it.
template <typename Scalar, int P, typename Eval>
RefineCovariance<Scalar, P> refine_covariance(
    const Eval& ev, Scalar dof, Loss loss, Scalar cs,
    const Eigen::Matrix<Scalar, P, 1>& prior_information = Eigen::Matrix<Scalar, P, 1>::Zero()) noexcept {
  using PMatrix = Eigen::Matrix<Scalar, P, P>;
  constexpr Scalar eps = std::numeric_limits<Scalar>::epsilon();
  RefineCovariance<Scalar, P> out;
  out.variance = (ev.cost - ev.prior_cost) / dof;
  if (loss != Loss::None && cs > Scalar(0)) {
    const Scalar mean_dpsi = ev.dpsi / Scalar(ev.used);
    out.variance = mean_dpsi > Scalar(0) ? (ev.psi2 / dof) / (mean_dpsi * mean_dpsi)
                                         : std::numeric_limits<Scalar>::infinity();
  }
  const Scalar resolvable = Scalar(P) * eps * std::sqrt(Scalar(ev.used));
  const auto inv = equilibrated_inverse(ev.h0);
  out.data_singular = !inv.factored || !(inv.pivot_ratio > resolvable);
  if (!out.data_singular) out.data_cov = out.variance * inv.inverse;
  const bool prior = prior_information.maxCoeff() > Scalar(0);
  if (!prior) {
    out.pivot_ratio = inv.pivot_ratio;
    out.singular = out.data_singular;
    out.cov = out.data_cov;
    return out;
  }
  if (!(out.variance > Scalar(0)) || !std::isfinite(out.variance)) return out;
  PMatrix post = ev.h0;
  post.diagonal() += out.variance * prior_information;
  const auto pinv = equilibrated_inverse(post);
  out.pivot_ratio = pinv.pivot_ratio;
  out.singular = !pinv.factored || !(out.pivot_ratio > resolvable);
  if (out.singular) return out;
  out.cov = out.variance * pinv.inverse;
  // The prior's share of the information along the worst direction: the largest eigenvalue of
  // D^1/2 C D^1/2 (D = diag(prior_information), C the posterior covariance), in [0, 1].
  const Eigen::Matrix<Scalar, P, 1> sd = prior_information.cwiseSqrt();
  const PMatrix m = sd.asDiagonal() * out.cov * sd.asDiagonal();
  const SmallSymmetricEigen<Scalar> es(PMatrix(Scalar(0.5) * (m + m.transpose())), false);
  if (es.info() == Eigen::Success)
    out.prior_share =
        std::min(Scalar(1), std::max(Scalar(0), es.template eigenvalues<P>().maxCoeff()));
  return out;
}

/// The prior's terms of refine_once() for a start of field strength `field`: 1 / sd_p^2 per
/// parameter (zero when options.prior is off, or the start's mean scale factor lies outside
/// [0.2, 5], where a field given in another unit than the data's would make the prior wrong)
/// and the centre x0 (b = 0, A = I).
template <typename Model, typename Scalar, int Dim>
struct RefinePriorTerms {
  using Theta = typename Refinement<Model, Scalar, Dim>::Theta;
  Theta information = Theta::Zero();
  Theta x0 = Theta::Zero();
  bool on() const noexcept { return information.maxCoeff() > Scalar(0); }
};

template <typename Model, typename Scalar, int Dim>
RefinePriorTerms<Model, Scalar, Dim> refine_prior_terms(
    const RefinePrior<Scalar>& prior, const typename Refinement<Model, Scalar, Dim>::Theta& start,
    Scalar field) noexcept {
  using R = Refinement<Model, Scalar, Dim>;
  using Par = typename R::Par;
  RefinePriorTerms<Model, Scalar, Dim> t;
  t.x0.template tail<R::Q>() = Par::distortion_parameters(R::Matrix::Identity());
  if (!prior.enabled || !(field > Scalar(0))) return t;
  const Scalar mean_scale = Par::distortion(start).diagonal().mean();
  if (!(mean_scale >= Scalar(0.2) && mean_scale <= Scalar(5))) return t;
  const Scalar sb = prior.hard_iron * field;
  t.information.template head<Dim>().setConstant(Scalar(1) / (sb * sb));
  if constexpr (std::is_same_v<Model, model::Sphere>) {
    t.information(Dim) = Scalar(1) / (prior.scale * prior.scale);
  } else {
    t.information.template segment<Dim>(Dim).setConstant(Scalar(1) / (prior.scale * prior.scale));
    if constexpr (std::is_same_v<Model, model::Full>)
      t.information.template tail<R::Q - Dim>().setConstant(Scalar(1) / (prior.cross * prior.cross));
  }
  return t;
}

/// For a start that estimated R: renormalises theta to det(A) = 1 (A R u unchanged), `field`
/// to R c and `cov` with them (to first order), c = det(A)^(1/Dim). Unchanged when det(A) <= 0
/// or A is not positive definite.
template <typename Model, typename Scalar, int Dim>
void refine_renormalise(typename Refinement<Model, Scalar, Dim>::Theta& theta,
                        typename Refinement<Model, Scalar, Dim>::PMatrix& cov,
                        typename Refinement<Model, Scalar, Dim>::PMatrix& data_cov,
                        Scalar& field) noexcept {
  using R = Refinement<Model, Scalar, Dim>;
  using Par = typename R::Par;
  using Matrix = typename R::Matrix;
  const Matrix a = Par::distortion(theta);
  const Scalar det = a.determinant();
  if (!(det > Scalar(0))) return;
  const Scalar c = std::pow(det, Scalar(1) / Scalar(Dim));
  Matrix w;
  if (!R::correction(theta, w)) return;  // not positive definite: refine_once() refuses it
  typename R::PMatrix t = R::PMatrix::Identity();
  for (int p = 0; p < R::Q; ++p) {
    // dA'/dtheta_p = (E_p - tr(W E_p) A / Dim) / c, in parameter coordinates.
    const Matrix ep = Par::direction(p);
    const Matrix da = (ep - (w * ep).trace() / Scalar(Dim) * a) / c;
    t.template block<R::Q, 1>(Dim, Dim + p) = Par::distortion_parameters(da);
  }
  theta.template tail<R::Q>() = Par::distortion_parameters(a / c);
  field = field * c;
  cov = (t * cov * t.transpose()).eval();
  data_cov = (t * data_cov * t.transpose()).eval();
}

/// log det of the symmetric `cov`, equilibrated (its entries span many decades); false unless
/// every diagonal entry and every pivot of the equilibrated LDLT is positive.
template <typename Scalar, int P>
bool covariance_log_det(const Eigen::Matrix<Scalar, P, P>& cov, Scalar& out) noexcept {
  const Eigen::Matrix<Scalar, P, 1> d = cov.diagonal();
  if (!(d.minCoeff() > Scalar(0))) return false;
  const Eigen::Matrix<Scalar, P, 1> dinv = d.cwiseSqrt().cwiseInverse();
  const Eigen::Matrix<Scalar, P, P> c = dinv.asDiagonal() * cov * dinv.asDiagonal();
  const SmallLdlt<Scalar> ldlt(c);
  const Eigen::Matrix<Scalar, P, 1> piv = ldlt.template vectorD<P>();
  if (ldlt.info() != Eigen::Success || !(piv.minCoeff() > Scalar(0))) return false;
  out = d.array().log().sum() + piv.array().log().sum();
  return std::isfinite(out);
}

/// One Levenberg-Marquardt run of refine() from `start` (options already checked): the robust
/// scale, lm_minimise() with Nielsen's damping, the covariance, the renormalisation, and the
/// result with its residual statistics and status (NumericalFailure without residuals,
/// Degenerate when singular, NotConverged at the iteration limit).
template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> refine_once(const typename SamplesView<Scalar, Dim>::type& samples,
                                          const FitResult<Scalar, Dim, Model>& start,
                                          const RefineOptions<Scalar>& options) {
  using R = detail::Refinement<Model, Scalar, Dim>;
  using Par = typename R::Par;
  using Theta = typename R::Theta;
  using Vector = typename R::Vector;
  using Matrix = typename R::Matrix;
  using PMatrix = typename R::PMatrix;
  constexpr int P = R::P;

  FitResult<Scalar, Dim, Model> out = start;
  out.refinement = RefineSummary<Scalar>{};
  out.refinement.loss = options.loss;
  out.refinement.starts = 1;
  const Scalar field = start.field_strength;
  Theta theta = Par::theta(start.calibration.hard_iron(), start.calibration.distortion());

  Scalar cs = Scalar(0);
  if (options.loss != Loss::None) {
    out.refinement.scale = refine_loss_scale<Model, Scalar, Dim>(samples, theta, field, options);
    cs = detail::loss_constant<Scalar>(options.loss) * out.refinement.scale;
  }

  RefineProblem<Model, Scalar, Dim> problem{samples, field, options.loss, cs, options.threads};
  const auto prior = refine_prior_terms<Model, Scalar, Dim>(options.prior, theta, field);
  const auto samples_at_start =
      R::evaluate(samples, theta, field, options.loss, cs, true, options.threads);
  auto ev = problem.with_prior(samples_at_start, theta);  // no prior yet: the samples' alone
  if (!ev.valid || ev.used <= P) {
    out.set(Status::NumericalFailure,
            Reason<Scalar>::make(ReasonCode::RefineNoResiduals).counts(ev.used, P));
    return out;
  }
  out.refinement.refined = true;
  const Scalar dof = Scalar(ev.used - P);
  // The prior's scale lambda (header comment, "Prior"): the one given, the robust scale squared,
  // or the residual variance at the start, re-estimated at the solution.
  Scalar lambda = Scalar(0);
  if (prior.on()) {
    out.refinement.prior = true;
    lambda = options.prior.noise_variance > Scalar(0) ? options.prior.noise_variance
             : cs > Scalar(0)                        ? out.refinement.scale * out.refinement.scale
                                                     : ev.cost / dof;
    problem.precision = lambda * prior.information;
    problem.x0 = prior.x0;
    ev = problem.with_prior(samples_at_start, theta);
  }
  LmOptions<Scalar> lm;
  lm.max_iterations = options.max_iterations;
  lm.gradient_tolerance = options.gradient_tolerance;
  lm.step_tolerance = options.step_tolerance;
  lm.cost_tolerance = options.cost_tolerance;
  lm.initial_damping = options.initial_damping;
  lm.damping = Damping::Nielsen;
  lm.step_test = StepTest::Proposed;
  static_cast<LmSummary<Scalar>&>(out.refinement) = lm_minimise<P>(problem, theta, ev, lm, dof);
  const bool reestimate = prior.on() && !(options.prior.noise_variance > Scalar(0)) && !(cs > Scalar(0));
  for (int round = 0; reestimate && round < 2; ++round) {
    // A start far from the solution overstates the noise: weigh the prior again by the
    // residual variance at the solution when it differs by more than 20 %.
    const Scalar v = (ev.cost - ev.prior_cost) / dof;
    if (!(v > Scalar(0)) || std::abs(v / lambda - Scalar(1)) <= Scalar(0.2)) break;
    lambda = v;
    problem.precision = lambda * prior.information;
    ev = problem.evaluate(theta);
    const LmSummary<Scalar> again = lm_minimise<P>(problem, theta, ev, lm, dof);
    out.refinement.iterations += again.iterations;
    out.refinement.termination = again.termination;
    out.refinement.final_cost = again.final_cost;
  }
  out.refinement.outliers = ev.outliers;
  out.refinement.prior_variance = lambda;
  out.refinement.prior_cost = ev.prior_cost;

  auto cv = refine_covariance<Scalar, P>(ev, dof, options.loss, cs, prior.information);
  out.refinement.prior_share = cv.prior_share;
  out.refinement.noise_sigma = std::sqrt(cv.variance);
  if (options.loss == Loss::None) out.refinement.scale = out.refinement.noise_sigma;
  if (prior.on() && !cv.singular)
    out.refinement.log_det_known = covariance_log_det<Scalar, P>(
        PMatrix(Scalar(0.5) * (cv.cov + cv.cov.transpose())), out.refinement.log_det_posterior);
  Scalar field_out = field;
  if (start.field_estimated)
    refine_renormalise<Model, Scalar, Dim>(theta, cv.cov, cv.data_cov, field_out);
  cv.cov = (Scalar(0.5) * (cv.cov + cv.cov.transpose())).eval();
  cv.data_cov = (Scalar(0.5) * (cv.data_cov + cv.data_cov.transpose())).eval();

  Matrix w;
  if (!R::correction(theta, w) || !theta.allFinite()) {
    out = start;
    out.refinement.refined = false;
    return out;
  }
  const Vector b = theta.template head<Dim>();
  if constexpr (std::is_same_v<Model, model::Axis>) {
    out.calibration = Calibration<Scalar, Dim>::from_scale_factors(b, Par::distortion(theta).diagonal());
  } else {
    out.calibration = Calibration<Scalar, Dim>(b, w, Model::kind);
  }
  out.field_strength = field_out;
  out.covariance = cv.cov;
  out.covariance_known = !cv.singular && cv.cov.allFinite();
  out.data_covariance = cv.data_cov;
  out.data_covariance_known = !cv.data_singular && cv.data_cov.allFinite();
  const auto stats = detail::magnitude_residuals<Scalar, Dim>(
      samples, field_out, [&](const auto& h) { return (w * (h - b)).squaredNorm(); }, true);
  out.residual_rms = stats.rms;
  out.residual_max = stats.max;
  out.residual_max_known = true;

  const auto& sum = out.refinement;
  if (cv.singular) {
    out.set(Status::Degenerate,
            Reason<Scalar>::make(ReasonCode::RefineSingular).values(cv.pivot_ratio));
  } else if (sum.termination == Termination::MaxIterations) {
    out.set(Status::NotConverged, Reason<Scalar>::make(ReasonCode::RefineNotConverged)
                                      .counts(sum.iterations)
                                      .values(sum.initial_cost, sum.final_cost));
  } else {
    out.set(Status::Ok,
            Reason<Scalar>::make(ReasonCode::OkRefined).counts(sum.iterations, sum.outliers));
  }
  return out;
}

}  // namespace detail

/// Refines `start` (an Ok fit of the same model on these or other samples) on `samples` (one
/// reading per column, sensor frame, data's unit) by maximum likelihood; see the header comment
/// (and its second start, for the axis and full models). Returns the refined FitResult with
/// `covariance_known`, its `refinement` summary, and the residual statistics of the refined
/// calibration (calibrated unit, as the two-step reports them). A start that is not Ok is
/// returned unchanged (refinement.refined false). Non-finite samples are skipped. Does not
/// allocate with options.threads 1 (the default; std::thread allocates when it is more).
template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> refine(
    const typename detail::SamplesView<Scalar, Dim>::type& samples,
    const FitResult<Scalar, Dim, Model>& start, const RefineOptions<Scalar>& options = {}) {
  if (!start.ok()) {
    FitResult<Scalar, Dim, Model> out = start;
    out.refinement = RefineSummary<Scalar>{};
    out.refinement.loss = options.loss;
    return out;
  }
  if (const InvalidOption<Scalar> bad = invalid_option(options)) {
    FitResult<Scalar, Dim, Model> out = start;
    out.refinement = RefineSummary<Scalar>{};
    out.refinement.loss = options.loss;
    out.set(Status::InvalidOption,
            Reason<Scalar>::make(ReasonCode::RefineInvalidOption).invalid(bad));
    return out;
  }
  auto first = detail::refine_once<Model>(samples, start, options);
  if constexpr (std::is_same_v<Model, model::Sphere>) {
    return first;
  } else {
    const Scalar field = start.field_strength;
    const Scalar rs = options.restart_sigma;
    // With a prior, a first result the prior finds implausible (its chi-square above
    // kPriorRestartChi2) is tried again as well.
    const auto& fs = first.refinement;
    const bool plausible = !fs.prior || !(fs.prior_variance > Scalar(0)) ||
                           fs.prior_cost <= kPriorRestartChi2<Scalar> * fs.prior_variance;
    const bool well_determined = first.ok() && fs.refined && first.covariance_known &&
                                 rs > Scalar(0) && plausible &&
                                 first.hard_iron_sigma().norm() <= rs * field;
    if (!(field > Scalar(0)) || std::isinf(rs) || well_determined) return first;
    // With a robust loss the two runs' costs compare only at one scale: the first run's.
    const bool robust = options.loss != Loss::None;
    if (robust && !(first.refinement.refined && first.refinement.scale > Scalar(0))) return first;
    TwoStepOptions<Scalar> so;
    so.min_coverage = Scalar(0);  // the start was accepted already
    if (!start.field_estimated) so.field_strength = field;
    auto sphere = TwoStep<Scalar, Dim, model::Sphere>().fit(samples, so);
    if (sphere.ok() && robust && options.robust_start_iterations > 0)
      sphere = robust_two_step<model::Sphere>(samples, sphere, so, options.robust_start_iterations);
    if (!sphere.ok() || !(sphere.field_strength > Scalar(0))) return first;
    // The sphere model's fit (offset and common scale) at this refinement's R: its corrected
    // radius is sphere.field_strength, so W = (R / R_s) W_s.
    FitResult<Scalar, Dim, Model> second_start = start;
    second_start.calibration = Calibration<Scalar, Dim>(
        sphere.calibration.hard_iron(),
        (field / sphere.field_strength) * sphere.calibration.correction(), Model::kind);
    RefineOptions<Scalar> o2 = options;
    if (robust) o2.loss_scale = first.refinement.scale;
    // The prior weighed as in the first run, so that the costs compare.
    if (first.refinement.prior) o2.prior.noise_variance = first.refinement.prior_variance;
    auto second = detail::refine_once<Model>(samples, second_start, o2);
    auto usable = [](const FitResult<Scalar, Dim, Model>& r) {
      return r.refinement.refined && (r.ok() || r.status == Status::NotConverged);
    };
    // The lower cost is kept when it is not less determined: the second result needs a
    // covariance, and a hard-iron sigma no larger than the first's (a barely determined fit's
    // likelihood can keep falling along ever larger ellipsoids, its sigma growing with them).
    // After a first run that failed (singular, or no estimate) only an Ok second is taken, and
    // never at a cost above the given start's (the first run's initial cost).
    // With a prior the costs are the posterior's, which does not fall along larger ellipsoids:
    // the lower cost is kept.
    bool take = false;
    if (usable(second) && second.covariance_known) {
      if (usable(first))
        take = second.refinement.final_cost < first.refinement.final_cost &&
               (!first.covariance_known || first.refinement.prior ||
                second.hard_iron_sigma().norm() <= first.hard_iron_sigma().norm());
      else
        take = second.ok() && (!first.refinement.refined ||
                               second.refinement.final_cost <= first.refinement.initial_cost);
    }
    FitResult<Scalar, Dim, Model>& kept = take ? second : first;
    kept.refinement.starts = 2;
    kept.refinement.second_start_kept = take;
    if (take && first.refinement.refined) {
      // The cost the refinement started from is the given start's.
      kept.refinement.initial_cost = first.refinement.initial_cost;
      if (kept.status == Status::NotConverged)
        kept.set(Status::NotConverged, Reason<Scalar>::make(ReasonCode::RefineNotConverged)
                                           .counts(kept.refinement.iterations)
                                           .values(kept.refinement.initial_cost,
                                                   kept.refinement.final_cost));
    }
    return kept;
  }
}

/// The two-step fit, protected against spikes: starting from `start` (an Ok two-step fit of
/// these samples), refits the linear step `iterations` times with the streaming accumulator and
/// Cauchy weights 1 / (1 + (r_k / (2.3849 s))^2) on the calibrated residuals r_k of the previous
/// fit (s = 1.4826 x their median |r_k|). Returns the last Ok fit (the start if none was), with
/// refinement.start_reweightings set. No allocation.
template <typename Model, typename Scalar, int Dim>
FitResult<Scalar, Dim, Model> robust_two_step(
    const typename detail::SamplesView<Scalar, Dim>::type& samples,
    const FitResult<Scalar, Dim, Model>& start, const TwoStepOptions<Scalar>& options,
    int iterations) {
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  FitResult<Scalar, Dim, Model> best = start;
  if (!start.ok()) return best;
  int done = 0;
  for (int i = 0; i < iterations; ++i) {
    const auto& cal = best.calibration;
    const Scalar field = best.field_strength;
    auto resid = [&](Eigen::Index k, Scalar& v) {
      const Vector h = samples.col(k);
      if (!h.allFinite()) return false;
      v = cal.apply(h).norm() - field;
      return std::isfinite(v);
    };
    const Scalar s = Scalar(1.4826) * detail::median_abs<Scalar>(samples.cols(), resid);
    if (!(s > Scalar(0))) break;
    const Scalar cs = detail::loss_constant<Scalar>(Loss::Cauchy) * s;
    TwoStepAccumulator<Scalar, Dim, Model> acc;
    Scalar v = Scalar(0);
    for (Eigen::Index k = 0; k < samples.cols(); ++k) {
      if (!resid(k, v)) continue;
      acc.add(samples.col(k), Scalar(1) / (Scalar(1) + (v / cs) * (v / cs)));
    }
    auto trial = acc.solve(options);
    if (!trial.ok()) break;
    best = trial;
    ++done;
  }
  best.refinement.start_reweightings = done;
  return best;
}

/// The two-step fit of `Model`, made robust when options.loss asks for it (robust_two_step()),
/// then refined (refine()). A two-step refusal is returned as it is. `samples`: a Dim x N
/// matrix (or Map) of readings, one per column, viewed without a copy.
template <typename Model = model::Axis, typename Derived>
FitResult<typename Derived::Scalar, Derived::RowsAtCompileTime, Model> refined_fit(
    const Eigen::MatrixBase<Derived>& samples_in,
    const TwoStepOptions<typename Derived::Scalar>& fit_options = {},
    const RefineOptions<typename Derived::Scalar>& refine_options = {}) {
  using Scalar = typename Derived::Scalar;
  constexpr int Dim = Derived::RowsAtCompileTime;
  static_assert(Dim == 2 || Dim == 3, "magcal: samples must have 2 or 3 rows");
  const typename detail::SamplesView<Scalar, Dim>::type samples(samples_in.derived());
  FitResult<Scalar, Dim, Model> start = TwoStep<Scalar, Dim, Model>().fit(samples, fit_options);
  if (!start.ok()) return start;
  int reweighted = 0;
  if (refine_options.loss != Loss::None && refine_options.robust_start_iterations > 0) {
    start = robust_two_step<Model>(samples, start, fit_options,
                                   refine_options.robust_start_iterations);
    reweighted = start.refinement.start_reweightings;
  }
  auto out = refine<Model>(samples, start, refine_options);
  out.refinement.start_reweightings = reweighted;
  return out;
}

}  // namespace magcal
