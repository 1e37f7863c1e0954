// magcal: streaming accumulation of the two-step normal equations, in O(1) memory, over any
// calibration model (models/tags.hpp; model::Axis, the paper's, by default).
//
// The accumulator keeps the weighted Gram matrix G = sum w z z^T of the model's basis z(x) of
// each centred reading x = h - c (axis: z = [x_1^2 .. x_D^2, x_1 .. x_D, 1]), as the sums of its
// distinct moments (axis 3-D: 25 for the 28 entries; full 35 for 55; see detail/moments.hpp),
// assembled into G at solve(). The regression row
// and target of the model's linear first step (eq. 14 of Gebre-Egziabher et al. for the axis
// model) are a fixed linear map T of z, the same map the batch fit uses, so the normal
// equations of step one are T G T^T, and solve() gives the same least-squares solution as the
// batch QR fit (two_step.hpp), up to rounding. The same G holds every moment the sample mean,
// covariance and residual need.
//
// Numerics. Normal equations square the condition number of the regression. magcal limits the
// damage in three ways, and documents what remains:
// - Centring: readings are taken relative to a reference c fixed before accumulation (the first
//   accepted sample by default, or a prior hard-iron estimate, which is best: centred on the
//   ellipsoid's centre, the columns x and x^2 are nearly orthogonal). Without it, readings in nT
//   put x^4 near 1e20 beside a weight of 1 and float keeps no digit of the solution.
// - Equilibration: at solve time the normal matrix is scaled to unit diagonal (Jacobi scaling)
//   before it is decomposed, so the unit of the data does not matter.
// - Accumulation in blocks: each sample goes into partial sums of the moments; every 256 samples
//   they are folded into the totals. Rounding then grows with 256 + N / 256 rather than N,
//   which keeps float useful for 10^6 samples (see the tests for the measured figures). The
//   block add() of many samples keeps lane sums of 32 samples each under the same partial sums
//   (detail/moments.hpp), so its rounding is no worse.
// What remains: in float, expect relative errors of the offset of order 1e-4 of the field
// after 10^6 samples centred on the first sample; in double, agreement with the batch QR
// solution to about 1e-10 relative.
#pragma once

#include "magcal/core/assert.hpp"
#include "magcal/core/options.hpp"
#include "magcal/detail/linear_model.hpp"
#include "magcal/detail/moments.hpp"
#include "magcal/fit/fit_result.hpp"
#include "magcal/models/axis.hpp"
#include "magcal/models/full.hpp"
#include "magcal/models/sphere.hpp"

#include <Eigen/Core>
#include <Eigen/Cholesky>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace magcal {

/// Streaming two-step calibration of `Model`: add() readings as they arrive, solve() at any
/// time.
///
/// Memory is O(1): sizeof is a few hundred bytes (docs/results/ lists it per type). add() allocates
/// nothing; solve() allocates nothing. Accumulators built on the same reference merge exactly;
/// on different references, merge() re-centres the other one exactly (a linear change of basis)
/// before adding it.
template <typename Scalar_, int Dim_, typename Model_ = model::Axis>
class TwoStepAccumulator {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");

 public:
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  using Model = Model_;
  using Algebra = detail::Algebra<Model, Scalar, Dim>;
  static constexpr int K = Algebra::K;
  static constexpr int P = Algebra::P;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Result = FitResult<Scalar, Dim, Model>;
  using Options = TwoStepOptions<Scalar>;
  using Sums = detail::MomentSums<Algebra>;
  using Samples = Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>;
  using Weights = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  /// Centres on the first accepted sample.
  TwoStepAccumulator() = default;
  /// Centres on `reference` (sensor frame, data's unit), e.g. a prior hard-iron estimate.
  explicit TwoStepAccumulator(const Vector& reference) : reference_(reference), has_reference_(true) {
    update_plain();
  }

  /// Exponential forgetting for slowly drifting hard iron: before each add, everything so far
  /// is multiplied by `lambda` in (0, 1]; the memory is about 1 / (1 - lambda) samples.
  /// 1 (the default) keeps every sample at full weight.
  void set_forgetting_factor(Scalar lambda) {
    MAGCAL_ENSURE(lambda > Scalar(0) && lambda <= Scalar(1), "forgetting factor must lie in (0, 1]");
    lambda_ = lambda;
    update_plain();
  }
  Scalar forgetting_factor() const noexcept { return lambda_; }

  /// Adds one reading `h` (sensor frame, data's unit) with weight `weight` >= 0 (an inverse
  /// variance, relative). Returns false, and counts the sample as rejected, when h, its offset
  /// h - reference() or the weight is not finite, or the weight is negative.
  bool add(const Vector& h, Scalar weight = Scalar(1)) noexcept {
    // The common case (weight 1, a reference, no forgetting) tests one flag and the offset;
    // with SIMD only (see Sums::kUnitPath).
    if constexpr (Sums::kUnitPath) {
      if (plain_ && weight == Scalar(1)) {
        if (sums_.add_unit(h, reference_)) return true;
        ++rejected_;
        return false;
      }
    }
    return add_general(h, weight);
  }

  /// Adds many readings, one per column of `h` (a Dim x N matrix; sensor frame, data's unit),
  /// with weight 1: the same sums as add() of each column in turn, to rounding, vectorised
  /// across the samples (several times faster; the benchmark has the figures). Columns that
  /// add() would reject (not finite, or an offset from the reference that overflows) are
  /// rejected and counted the same way. Returns the number
  /// accepted. Pass a matrix or a block of whole columns: an argument that Eigen::Ref cannot
  /// view without a copy (another scalar type, a strided view) is copied to the heap first.
  /// A row count other than Dim is a compile error when it is fixed, a failed MAGCAL_ENSURE
  /// when it is known only at run time (hence not noexcept: the handler may throw).
  template <typename Derived, typename = std::enable_if_t<Derived::ColsAtCompileTime != 1>>
  Eigen::Index add(const Eigen::MatrixBase<Derived>& h) {
    static_assert(Derived::RowsAtCompileTime == Dim || Derived::RowsAtCompileTime == Eigen::Dynamic,
                  "add(): the samples are the columns of a Dim x N matrix");
    MAGCAL_ENSURE(h.rows() == Dim, "add(): the samples are the columns of a Dim x N matrix");
    return add_many(h, nullptr);
  }

  /// As above, with weight `weights(k)` >= 0 for column k (the same rules as add()'s weight).
  template <typename Derived, typename WeightsDerived,
            typename = std::enable_if_t<Derived::ColsAtCompileTime != 1>>
  Eigen::Index add(const Eigen::MatrixBase<Derived>& h,
                   const Eigen::MatrixBase<WeightsDerived>& weights) {
    static_assert(Derived::RowsAtCompileTime == Dim || Derived::RowsAtCompileTime == Eigen::Dynamic,
                  "add(): the samples are the columns of a Dim x N matrix");
    MAGCAL_ENSURE(h.rows() == Dim, "add(): the samples are the columns of a Dim x N matrix");
    MAGCAL_ENSURE(weights.size() == h.cols(), "add(): one weight per column");
    const Eigen::Ref<const Weights> w(weights.derived());
    return add_many(h, &w);
  }

  /// Adds the sums of `other`. When the references differ, `other` is re-centred onto this
  /// one exactly first. Forgetting is not applied to `other`.
  void merge(const TwoStepAccumulator& other) noexcept {
    if (!other.has_reference_) {
      rejected_ += other.rejected_;
      return;
    }
    if (!has_reference_) {
      *this = other;
      return;
    }
    if (other.reference_ == reference_) {
      sums_.merge(other.sums_);
    } else {
      Sums moved = other.sums_;
      moved.transform(Algebra::shift(other.reference_ - reference_));
      sums_.merge(moved);
    }
    rejected_ += other.rejected_;
  }

  /// Forgets every sample and the rejected count. The reference, whether given at construction
  /// or adopted from the first sample, is kept; reset(false) drops it too, and the next accepted
  /// sample becomes the reference.
  void reset(bool keep_reference = true) noexcept {
    sums_.reset();
    rejected_ = 0;
    if (!keep_reference) has_reference_ = false;
    update_plain();
  }

  /// Solves the model's first step from the normal equations and extracts the calibration (step
  /// two), with the checks and reason codes of the batch fit.
  Result solve(const Options& options = Options()) const noexcept;

  const Vector& reference() const noexcept { return reference_; }
  bool has_reference() const noexcept { return has_reference_; }
  std::int64_t count() const noexcept { return sums_.count(); }
  std::int64_t rejected() const noexcept { return rejected_; }
  /// The Gram matrix of the model's basis about reference(); see the file comment.
  Eigen::Matrix<Scalar, K, K> gram() const noexcept { return sums_.gram(); }

  /// Everything the accumulator holds, by value: to save it (a checkpoint, a pickle in the
  /// Python bindings, a message to another process) and rebuild it with from_state(). A
  /// rebuilt accumulator solves to the same bits and merges as the original; later add()s
  /// may round differently in the last place (the moments are read back from the Gram into the
  /// totals, the pending block folded in).
  struct State {
    Eigen::Matrix<Scalar, K, K> gram = Eigen::Matrix<Scalar, K, K>::Zero();  ///< as gram()
    Vector reference = Vector::Zero();
    bool has_reference = false;
    Scalar forgetting_factor = Scalar(1);
    std::int64_t count = 0;
    std::int64_t rejected = 0;
  };
  State state() const noexcept {
    return State{sums_.gram(), reference_, has_reference_, lambda_, sums_.count(), rejected_};
  }
  /// Rebuilds an accumulator from state(). The forgetting factor must lie in (0, 1]
  /// (MAGCAL_ENSURE, as set_forgetting_factor()).
  static TwoStepAccumulator from_state(const State& s) {
    TwoStepAccumulator a;
    a.set_forgetting_factor(s.forgetting_factor);
    a.sums_.assign(s.gram, s.count);
    a.reference_ = s.reference;
    a.has_reference_ = s.has_reference;
    a.rejected_ = s.rejected;
    a.update_plain();
    return a;
  }

 private:
  Eigen::Index add_many(const Eigen::Ref<const Samples>& h, const Eigen::Ref<const Weights>* weights) noexcept;

  // add() but the common case: checks the reading, adopts it as the reference if there is none,
  // applies the forgetting factor and adds it with its weight.
  bool add_general(const Vector& h, Scalar weight) noexcept {
    // A reading is rejected when its offset from the reference is not finite (so a reading that
    // is not finite is too), as add_unit() rejects it; the first reading, which becomes the
    // reference, is checked itself.
    const bool adopt = !has_reference_;
    if (!(std::isfinite(weight) && weight >= Scalar(0) && (!adopt || h.allFinite()))) {
      ++rejected_;
      return false;
    }
    if (adopt) {
      reference_ = h;
      has_reference_ = true;
      update_plain();
    }
    std::array<Scalar, Dim> x;
    if (!Sums::centred(h, reference_, x)) {
      ++rejected_;
      return false;
    }
    if (lambda_ != Scalar(1)) sums_.scale(lambda_);
    sums_.add(x, weight);
    return true;
  }

  void update_plain() noexcept { plain_ = has_reference_ && lambda_ == Scalar(1); }

  Sums sums_;
  Vector reference_ = Vector::Zero();
  bool has_reference_ = false;
  bool plain_ = false;  // has_reference_ and no forgetting: add() of weight 1 takes add_unit()
  Scalar lambda_ = Scalar(1);
  std::int64_t rejected_ = 0;
};


template <typename Scalar_, int Dim_, typename Model_>
auto TwoStepAccumulator<Scalar_, Dim_, Model_>::solve(const Options& options) const noexcept
    -> Result {
  using R = Reason<Scalar>;
  Result r;
  const std::int64_t count = sums_.count();
  r.samples = count;
  r.rejected = rejected_;
  if (!detail::check_options(options, r)) return r;
  if (count == 0) {
    if (rejected_ > 0)
      r.set(Status::NonFiniteInput, R::make(ReasonCode::NoFiniteSamples).counts(rejected_));
    else
      r.set(Status::TooFewSamples, R::make(ReasonCode::NoSamples));
    return r;
  }
  if (count < P) {
    r.set(Status::TooFewSamples, R::make(ReasonCode::TooFewSamples).counts(count, P));
    return r;
  }
  const Eigen::Matrix<Scalar, K, K> g = sums_.gram();
  if (!g.allFinite()) {
    r.set(Status::NumericalFailure, R::make(ReasonCode::SumsOverflow));
    return r;
  }
  const auto m = detail::moments_from_gram<Algebra>(g);
  if (!(m.weight > Scalar(0))) {
    r.set(Status::TooFewSamples, R::make(ReasonCode::ZeroWeight));
    return r;
  }
  if (!detail::check_coverage<Scalar, Dim>(m.covariance,
                                           reference_.norm() + std::sqrt(std::max(m.covariance.trace(), Scalar(0))),
                                           options.min_coverage, r))
    return r;

  // Normal equations of the first step, equilibrated to unit diagonal.
  const Eigen::Matrix<Scalar, Algebra::C, K> t = detail::dense_map<Algebra>();
  // Coefficient-based products: Eigen's blocked product (chosen above 20 of rows + columns +
  // depth) links a heap fallback into a bare-metal image and is no faster at these sizes.
  const Eigen::Matrix<Scalar, Algebra::C, K> tg = t.lazyProduct(g);
  const Eigen::Matrix<Scalar, Algebra::C, Algebra::C> gv = tg.lazyProduct(t.transpose());
  const Eigen::Matrix<Scalar, P, 1> rhs = gv.template topRightCorner<P, 1>();
  Eigen::Matrix<Scalar, P, 1> d;
  for (int j = 0; j < P; ++j) {
    if (!(gv(j, j) > Scalar(0))) {
      r.set(Status::Degenerate, R::make(ReasonCode::ZeroRegressor));
      return r;
    }
    d(j) = Scalar(1) / std::sqrt(gv(j, j));
  }
  // Equilibrated straight from gv's block (the same products as from a copy of the block): the
  // copy, unrolled in pieces at -Os, cost flash on the bare-metal image.
  const Eigen::Matrix<Scalar, P, P> ne =
      d.asDiagonal() * gv.template topLeftCorner<P, P>() * d.asDiagonal();
  const Eigen::LLT<Eigen::Matrix<Scalar, P, P>> llt(ne);
  if (!detail::check_conditioning<P, Scalar>(ne, llt, r)) return r;
  const Eigen::Matrix<Scalar, P, 1> theta = d.asDiagonal() * llt.solve(d.asDiagonal() * rhs);

  typename Algebra::Solution sol;
  if (!detail::finish_step_two<Algebra>(theta, options, reference_, Scalar(1), r, sol)) return r;
  // The algebraic residual e (the target minus the fitted regression) is proportional to
  // |m|^2 - R^2; to first order |m| - R = e / residual_denominator.
  const Scalar rss = std::max(gv(P, P) - theta.dot(rhs), Scalar(0));
  r.residual_rms = std::sqrt(rss / m.weight) / Algebra::residual_denominator(sol, r.field_strength);
  r.residual_max = Scalar(0);
  r.residual_max_known = false;
  detail::accept_if_finite(r);
  return r;
}

template <typename Scalar_, int Dim_, typename Model_>
Eigen::Index TwoStepAccumulator<Scalar_, Dim_, Model_>::add_many(
    const Eigen::Ref<const Samples>& h, const Eigen::Ref<const Weights>* weights) noexcept {
  const Eigen::Index n = h.cols();
  Eigen::Index accepted = 0;
  auto one = [&](Eigen::Index k) {
    accepted += add(h.col(k), weights ? (*weights)(k) : Scalar(1)) ? 1 : 0;
  };
  Eigen::Index k = 0;
  // Forgetting scales the sums before every sample: one at a time. Until a reference is
  // adopted (the first accepted sample), likewise.
  if (lambda_ != Scalar(1)) {
    for (; k < n; ++k) one(k);
    return accepted;
  }
  for (; k < n && !has_reference_; ++k) one(k);
  constexpr int Chunk = Sums::Chunk, L = Sums::L;
  while (n - k >= L) {
    const int c = int(std::min<Eigen::Index>(Chunk, (n - k) / L * L));
    const Scalar* w = weights ? weights->data() + k : nullptr;
    std::int64_t positive = c;
    bool usable = true;
    if (w) {
      const auto wc = Eigen::Map<const Eigen::Array<Scalar, Eigen::Dynamic, 1>>(w, c);
      usable = wc.allFinite() && (wc >= Scalar(0)).all();
      positive = (wc > Scalar(0)).count();
    }
    // A non-finite reading makes a non-finite sum: the chunk is then added one sample at a
    // time, which rejects exactly the samples add() rejects (and keeps an overflow of finite
    // readings as add() would). The sums are formed in place and tested without a branch per
    // sum (sum of v - v: 0, or NaN): a test that stopped at the first non-finite sum, and a
    // zeroed array assigned from the chunk's, took 10% of the 3-D full model's block add().
    if (usable) {
      const typename Sums::Sums s = Sums::chunk_sums(h, k, c, reference_, w);
      Scalar t(0);
      for (const Scalar v : s) t += v - v;
      usable = t == Scalar(0);
      if (usable) {
        sums_.add_sums(s, c, positive);
        accepted += c;
      }
    }
    if (!usable)
      for (Eigen::Index j = k; j < k + c; ++j) one(j);
    k += c;
  }
  for (; k < n; ++k) one(k);
  return accepted;
}

using TwoStepAccumulator2f = TwoStepAccumulator<float, 2>;
using TwoStepAccumulator2d = TwoStepAccumulator<double, 2>;
using TwoStepAccumulator3f = TwoStepAccumulator<float, 3>;
using TwoStepAccumulator3d = TwoStepAccumulator<double, 3>;

}  // namespace magcal
