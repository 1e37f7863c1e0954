// magcal internals: the sums of a model's distinct moments (moment_plan.hpp) that the streaming
// accumulator keeps (two_step_accumulator.hpp).
//
// Rounding. One sample at a time, each moment goes into a partial sum that is folded into the
// total every kBlock = 256 samples (rounding grows with 256 + N / 256 rather than N), the scheme
// the accumulator of the Gram entries used (add() of weight 1 may alternate between two banks
// of partial sums, each then holding half; its constant moment is counted, exactly). The block add() keeps L lane sums per
// moment (L = the SIMD width: sample k goes to lane k mod L), adds the lanes into the
// partial sum after every chunk of 32 L samples and folds as above: each lane sums at most 32
// samples, the partial sum at most 256 / (32 L) + 1 chunk sums, so its rounding is no worse.
// With more moments than registers hold lane sums for, the moments are summed in two passes
// over the chunk (13-16 moments: 2-D axis and full, 3-D sphere), or the chunk's basis is stored
// first and the moments summed a group at a time (3-D axis and full; see kOnePass): the same
// sums, in the same order (the same bits where the compiler does not contract multiply-adds
// into FMA). In 2-D (but for the full model in float: MomentLayout::kMirror) the moments are
// ordered in mirror pairs (x^4, y^4; ...; make_moment_plan), so that add() forms a packet of
// partial sums as one product of packets.
#pragma once

#include "magcal/detail/moment_plan.hpp"

#include <Eigen/Core>

#include <array>
#include <cstddef>
#include <cstdint>
#include <utility>

namespace magcal::detail {

/// Weighted sums of a model's distinct moments about a fixed reference, summed in blocks (see
/// the file comment). add(), add_sums() and chunk_sums() (the block path) touch no heap.
template <typename Alg>
class MomentSums {
 public:
  using Scalar = typename Alg::Scalar;
  static constexpr int Dim = Alg::Dim;
  static constexpr int K = Alg::K;
  using Layout = MomentLayout<Alg>;
  static constexpr int M = Layout::M;
  static constexpr int kBlock = 256;
  /// Lanes of the block path: the SIMD width Eigen uses for Scalar (1 without SIMD); wider
  /// lanes spill the accumulators (measured slower). add() uses LA below.
  static constexpr int L = Eigen::internal::packet_traits<Scalar>::size;
  /// Samples per chunk of the block path: each lane sums 32 of them.
  static constexpr int Chunk = 32 * L;
  /// How the block path sums a chunk's moments, by their number M (each threshold chosen by
  /// timing the paths side by side):
  /// - up to kOnePass: in one pass, the basis formed in registers and every moment's lane sums
  ///   beside it;
  /// - up to kTwoPasses (axis 2-D 13, sphere 3-D 14, full 2-D 15): in two passes, each forming
  ///   the basis again from the chunk; one pass keeps some lane sums on the stack, a
  ///   load-add-store chain every packet;
  /// - more (axis 3-D 25, full 3-D 35): the chunk's basis stored, then the moments summed kGroup
  ///   at a time, one pass over the stored rows each (one pass spills its lane sums every
  ///   packet; stored rows are slower for fewer moments).
  /// Every moment's lane sums see the same products in the same order on each path: the same
  /// bits without FMA contraction (with it, as under -march=native, the compiler may fuse the
  /// paths differently: 2.5e-15 of the sums).
  static constexpr int kOnePass = 12;
  static constexpr int kTwoPasses = 16;
  static constexpr int kGroup = 12;
  /// Width of add()'s packets over the partial sums: Eigen's SIMD width, capped at 16 bytes
  /// (so that the object's size and alignment, at most 16, do not change with -mavx or
  /// -march=native; malloc's 16 bytes suffice); 1 without SIMD or without GCC/Clang vectors.
#if defined(__GNUC__)
  static constexpr int LA = L < 16 / int(sizeof(Scalar)) ? L : 16 / int(sizeof(Scalar));
#else
  static constexpr int LA = 1;
#endif
  /// Whether the accumulator's add() takes add_unit() for readings of weight 1: with SIMD only
  /// (where it was measured). Without, add_unit() is never used, and the count of its readings
  /// is never converted to Scalar: on a Cortex-M4F that conversion (int64 to float) linked
  /// libgcc's software float helpers, and a second copy of the moments' code cost flash (the
  /// axis image went over its 12 kB target), for no forwarding chain to hide on an in-order
  /// core.
  static constexpr bool kUnitPath = LA > 1;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Gram = Eigen::Matrix<Scalar, K, K>;
  using Sums = std::array<Scalar, M>;

  MomentSums() { reset(); }

  void reset() noexcept {
    total_.fill(Scalar(0));
    part_.fill(Scalar(0));
    in_part_ = 0;
    units_ = 0;
    weighted_ = 0;
  }

  /// Samples of positive weight added so far.
  std::int64_t count() const noexcept { return units_ + weighted_; }

  /// Adds the moments of the reading h centred on c, x = h - c, with weight 1, when every
  /// coordinate of x is finite; returns false, and adds nothing, otherwise (h not finite, or
  /// h - c overflows). The fast path of add(): the constant moment (the sum of the weights,
  /// here 1 each) is not summed but counted, and the same counter closes the blocks and picks
  /// the bank (see Banks), so a call updates one counter, and one packet fewer where the
  /// constant is a packet alone (every double model but the 3-D sphere; in float the axis
  /// model and the 2-D sphere).
  template <typename H>
  bool add_unit(const H& h, const Vector& c) noexcept {
    static_assert(kUnitPath, "magcal: add_unit() is the fast path of SIMD builds only");
    std::array<Scalar, Dim> x;
    if (!centred(h, c, x)) return false;
    Scalar* bank = part_.data();
    if constexpr (Banks == 2) bank += std::size_t(units_ & 1) * Stride;
    add_one<false>(x, Scalar(1), bank, std::make_integer_sequence<int, Groups>());
    if ((++units_ & (kBlock - 1)) == 0) fold();
    return true;
  }

  /// x = h - c; true when every coordinate of x is finite (false when h is not, or h - c
  /// overflows).
  template <typename H>
  static bool centred(const H& h, const Vector& c, std::array<Scalar, Dim>& x) noexcept {
#if defined(__GNUC__)
    if constexpr (Dim == 2 && LA == 2) {
      // 2-D double in one packet: x and its test formed packed, which the compiler otherwise
      // forms both packed and one coordinate at a time.
      typedef Scalar Pair __attribute__((vector_size(sizeof(Scalar) * 2)));
      const Pair hv = {h(0), h(1)}, cv = {c(0), c(1)};
      const Pair xv = hv - cv;
      const Pair t = xv - xv;
      x[0] = xv[0];
      x[1] = xv[1];
      return t[0] + t[1] == Scalar(0);
    }
#endif
    x[0] = h(0) - c(0);
    Scalar t = x[0] - x[0];  // 0, or NaN when x[0] is not finite
    for (int d = 1; d < Dim; ++d) {
      x[std::size_t(d)] = h(d) - c(d);
      t += x[std::size_t(d)] - x[std::size_t(d)];
    }
    return t == Scalar(0);
  }

  /// Adds the moments of the centred reading x (as centred() formed it) with weight w >= 0.
  void add(const std::array<Scalar, Dim>& x, Scalar w) noexcept {
    add_one<true>(x, w, part_.data(), std::make_integer_sequence<int, Groups>());
    if (w > Scalar(0)) ++weighted_;
    if (++in_part_ >= kBlock) fold();
  }

  /// Adds sums formed elsewhere (a chunk of the block path) of `samples` samples, `positive`
  /// of them of positive weight.
  void add_sums(const Sums& s, int samples, std::int64_t positive) noexcept {
    for (int m = 0; m < M; ++m) part_[std::size_t(m)] += s[std::size_t(m)];
    weighted_ += positive;
    in_part_ += samples;
    if (in_part_ >= kBlock) fold();
  }

  /// Multiplies everything so far by `lambda` (exponential forgetting); the counted constant
  /// moment of add_unit()'s samples is moved into the sums first.
  void scale(Scalar lambda) noexcept {
    settle_units();
    for (int m = 0; m < M; ++m) total_[std::size_t(m)] *= lambda;
    for (Scalar& v : part_) v *= lambda;
  }

  /// Adds another set of sums about the same reference.
  void merge(const MomentSums& other) noexcept {
    fold();
    for (int m = 0; m < M; ++m)
      total_[std::size_t(m)] += other.total_[std::size_t(m)] + other.part(m);
    units_ += other.units_;
    weighted_ += other.weighted_;
  }

  /// Replaces the sums by those of the Gram S G S' (a change of basis z' = S z, e.g. a new
  /// reference): each moment is read from its representative entry. The count is kept.
  void transform(const Gram& s) noexcept {
    const Gram sg = s.lazyProduct(gram());  // coefficient-based: no blocked product on bare metal
    assign(sg.lazyProduct(s.transpose()), count());
  }

  /// Replaces the sums by those of the Gram `g` (as gram() returned it; each moment is read
  /// from its representative entry of the upper triangle) and the count by `count`: restores
  /// saved sums.
  void assign(const Gram& g, std::int64_t count) noexcept {
    reset();
    for (int m = 0; m < M; ++m)
      total_[std::size_t(m)] = g(Layout::first[std::size_t(m)], Layout::second[std::size_t(m)]);
    weighted_ = count;
  }

  /// The Gram matrix sum w z z' assembled from the moments.
  Gram gram() const noexcept {
    Sums s;
    for (int m = 0; m < M; ++m) s[std::size_t(m)] = total_[std::size_t(m)] + part(m);
    if constexpr (kUnitPath) s[std::size_t(M - 1)] += Scalar(units_);  // exact below 2^53 (double), 2^24 (float)
    Gram g;
    for (int t = 0; t < Layout::T; ++t) {
      const CompactGramTerm& e = Layout::map[std::size_t(t)];
      const Scalar v = e.coef == 1 ? s[std::size_t(e.moment)] : Scalar(e.coef) * s[std::size_t(e.moment)];
      g(e.row, e.col) = e.assign ? v : g(e.row, e.col) + v;
    }
    for (int i = 0; i < K; ++i)
      for (int j = i + 1; j < K; ++j) g(j, i) = g(i, j);
    return g;
  }

  /// The moment sums of columns first .. first + n - 1 of `h` (a Dim x N Eigen::Ref) centred
  /// on c, with weights w[0 .. n - 1] (null: weight 1). n <= Chunk, a multiple of L. No checks.
  template <typename H>
  static Sums chunk_sums(const H& h, Eigen::Index first, int n, const Vector& c, const Scalar* w) noexcept {
    // The chunk, centred and transposed (one contiguous row per axis; on the grouped path the
    // row of the coordinate's basis term), written before it is read: building the lanes from
    // scalar stores just before the vector loads would stall on store forwarding.
    if constexpr (M > kTwoPasses) {
      static_assert(kCoordinatesAreTerms, "magcal: the block path's stored rows need every coordinate as a term");
      Eigen::Array<Scalar, Chunk, K> zt;
      for (int k = 0; k < n; ++k)
        for (int d = 0; d < Dim; ++d) zt(k, kCoordinateTerm[std::size_t(d)]) = h(d, first + k) - c(d);
      return grouped_chunk_sums(zt, n, w);
    } else {
      Eigen::Array<Scalar, Chunk, Dim> xt;
      for (int k = 0; k < n; ++k)
        for (int d = 0; d < Dim; ++d) xt(k, d) = h(d, first + k) - c(d);
      if constexpr (M > kOnePass) return two_pass_chunk_sums(xt, n, w);
      else return one_pass_chunk_sums(xt, n, w);
    }
  }

 private:
  // The block path for up to kOnePass moments: one pass over the chunk, the basis formed in
  // registers and every moment's lane sums beside it.
  template <typename X>
  static Sums one_pass_chunk_sums(const X& xt, int n, const Scalar* w) noexcept {
    Sums s;
    basis_pass<0>(xt, n, w, s, std::make_integer_sequence<int, M>());
    return s;
  }

  // One sample, in scalars throughout: the basis from its description (an Eigen packet
  // operation reading a vector just written element by element would stall on store
  // forwarding), w z_a formed once per term, the moments unrolled.
  template <int... a>
  static void basis_scalars(const std::array<Scalar, Dim>& x, std::array<Scalar, K>& z,
                            std::integer_sequence<int, a...>) noexcept {
    ((z[std::size_t(a)] = term_scalar<a>(x)), ...);
  }

  template <int a>
  static Scalar term_scalar(const std::array<Scalar, Dim>& x) noexcept {
    constexpr BasisTerm t = Alg::basis_terms[std::size_t(a)];
    Scalar v = monomial_scalar<t.m[0].i, t.m[0].j>(x);
    if constexpr (t.count > 1) v += monomial_scalar<t.m[1].i, t.m[1].j>(x);
    if constexpr (t.count > 2) v += monomial_scalar<t.m[2].i, t.m[2].j>(x);
    return v;
  }

  template <int i, int j>
  static Scalar monomial_scalar(const std::array<Scalar, Dim>& x) noexcept {
    if constexpr (i < 0) return Scalar(1);
    else if constexpr (j < 0) return x[std::size_t(i)];
    else return x[std::size_t(i)] * x[std::size_t(j)];
  }

  // The partial sums are updated LA at a time, each group of LA one packet load and store at
  // the same aligned address every sample: element stores that the compiler pairs differently
  // from its loads (its SLP vectoriser does) stall on store forwarding from one add() to the
  // next, about twice the arithmetic's time in 2-D.
  template <bool Constant, int... g>
  static void add_one(const std::array<Scalar, Dim>& x, Scalar w, Scalar* bank,
                      std::integer_sequence<int, g...>) noexcept {
    std::array<Scalar, K> z, wz;
    basis_scalars(x, z, std::make_integer_sequence<int, K>());
    for (int a = 0; a < K - 1; ++a) wz[std::size_t(a)] = w * z[std::size_t(a)];
    wz[std::size_t(K - 1)] = w;
    (add_group<Constant, g>(wz, z, bank, std::make_integer_sequence<int, LA>()), ...);
  }

  // Whether slot m of the packets holds a moment of the sample: not the padding and, without
  // `Constant`, not the constant moment (the last: the entry (1, 1) in packed order; add_unit()
  // counts it instead).
  template <bool Constant, int m>
  static constexpr bool summed() noexcept { return m < M - 1 || (Constant && m == M - 1); }

  // Slot m's moment is factor_a * factor_b: w z_a and z_b (1 where b is the constant term);
  // 0 and 1 where the slot holds no moment.
  template <bool Constant, int m>
  static constexpr bool unit_factor() noexcept {
    if constexpr (summed<Constant, m>()) return Layout::plan.b[std::size_t(m)] == K - 1;
    else return true;
  }
  template <bool Constant, int m>
  static Scalar factor_a(const std::array<Scalar, K>& wz) noexcept {
    if constexpr (summed<Constant, m>()) return wz[std::size_t(Layout::plan.a[std::size_t(m)])];
    else return Scalar(0);
  }
  template <bool Constant, int m>
  static Scalar factor_b(const std::array<Scalar, K>& z) noexcept {
    if constexpr (unit_factor<Constant, m>()) return Scalar(1);
    else return z[std::size_t(Layout::plan.b[std::size_t(m)])];
  }

  // Moment m of the sample, or 0 where the slot holds none.
  template <bool Constant, int m>
  static Scalar moment_or_zero(const std::array<Scalar, K>& wz, const std::array<Scalar, K>& z) noexcept {
    if constexpr (unit_factor<Constant, m>()) return factor_a<Constant, m>(wz);
    else return factor_a<Constant, m>(wz) * factor_b<Constant, m>(z);
  }

  template <bool Constant, int g, int... l>
  static void add_group(const std::array<Scalar, K>& wz, const std::array<Scalar, K>& z, Scalar* bank,
                        std::integer_sequence<int, l...>) noexcept {
    if constexpr (!Constant && g * LA >= M - 1) {
      return;  // a packet of the constant moment alone: add_unit() counts it
    } else {
#if defined(__GNUC__)
      // GCC/Clang vectors built from the scalars in registers (an Eigen packet filled element
      // by element goes through memory and stalls on store forwarding itself). The packet of
      // moments is the product of a packet of factors w z_a and one of factors z_b, where the
      // compiler finds them among the vectors it has (in 2-D, (x^2, y^2) times (x, y) or its
      // swap), rather than the packet of scalar products (the same products, so the same
      // bits).
      //
      // No may_alias: a GCC vector of Scalar aliases Scalar (the partial sums, read as scalars
      // at fold() and gram()) and nothing else, so after each packet store the compiler keeps
      // the sample counter and the caller's loop state (data pointer, bound) in registers
      // rather than reloading them (Clang treats vectors as aliasing everything: no change).
      typedef Scalar Packet __attribute__((vector_size(sizeof(Scalar) * LA)));
      const Packet fa = {factor_a<Constant, g * LA + l>(wz)...};
      Packet v = fa;
      if constexpr (!(unit_factor<Constant, g * LA + l>() && ...)) {
        const Packet fb = {factor_b<Constant, g * LA + l>(z)...};
        v = fa * fb;
      }
      *reinterpret_cast<Packet*>(bank + g * LA) += v;
#else
      ((bank[g * LA + l] += moment_or_zero<Constant, g * LA + l>(wz, z)), ...);
#endif
    }
  }

  // The basis of the L samples at g of the centred, transposed chunk xt.
  template <typename X>
  static std::array<Eigen::Array<Scalar, L, 1>, K> chunk_basis(const X& xt, int g) noexcept {
    std::array<Eigen::Array<Scalar, L, 1>, Dim> x;
    for (int d = 0; d < Dim; ++d) x[std::size_t(d)] = xt.col(d).template segment<L>(g);
    std::array<Eigen::Array<Scalar, L, 1>, K> z;
    basis_lanes(x, z, std::make_integer_sequence<int, K>());
    return z;
  }

  // w z_a for every term of the basis z of L samples with weights w[0 .. L - 1] (w alone for the
  // constant): what lane_moment() multiplies by z_b.
  static std::array<Eigen::Array<Scalar, L, 1>, K> weighted_lanes(const Scalar* w,
                                                                  const std::array<Eigen::Array<Scalar, L, 1>, K>& z) noexcept {
    using Lane = Eigen::Array<Scalar, L, 1>;
    const Lane wl = Eigen::Map<const Lane>(w);
    std::array<Lane, K> wz;
    for (int a = 0; a < K - 1; ++a) wz[std::size_t(a)] = wl * z[std::size_t(a)];
    wz[std::size_t(K - 1)] = wl;
    return wz;
  }

  template <typename Lanes, typename Terms, int... a>
  static void basis_lanes(const Lanes& x, Terms& z, std::integer_sequence<int, a...>) noexcept {
    ((z[std::size_t(a)] = term_lanes<a>(x)), ...);
  }

  template <int a, typename Lanes>
  static auto term_lanes(const Lanes& x) noexcept {
    using Lane = typename Lanes::value_type;
    constexpr BasisTerm t = Alg::basis_terms[std::size_t(a)];
    Lane v = monomial_lanes<t.m[0].i, t.m[0].j>(x);
    if constexpr (t.count > 1) v += monomial_lanes<t.m[1].i, t.m[1].j>(x);
    if constexpr (t.count > 2) v += monomial_lanes<t.m[2].i, t.m[2].j>(x);
    return v;
  }

  template <int i, int j, typename Lanes>
  static typename Lanes::value_type monomial_lanes(const Lanes& x) noexcept {
    using Lane = typename Lanes::value_type;
    if constexpr (i < 0) return Lane::Ones();
    else if constexpr (j < 0) return x[std::size_t(i)];
    else return x[std::size_t(i)] * x[std::size_t(j)];
  }

  template <int m, typename Terms>
  static auto lane_moment(const Terms& wz, const Terms& z) noexcept {
    constexpr int a = Layout::plan.a[std::size_t(m)], b = Layout::plan.b[std::size_t(m)];
    if constexpr (b == K - 1) return wz[std::size_t(a)];
    else return (wz[std::size_t(a)] * z[std::size_t(b)]).eval();
  }

  // The block path for more than kTwoPasses moments: the basis of every sample of the chunk,
  // one contiguous row per term, then the moments kGroup at a time, each group one pass over
  // those rows. chunk_sums() wrote the centred coordinates into their terms' rows; the other
  // terms but the constant, which lane_moment() never reads, are formed from them. Storing
  // every term instead (the coordinates copied from a chunk of their own, the constant's row
  // of ones) cost, ns per sample: 3-D axis double 4.18 (now 3.52), float 2.40 (2.02), 3-D full
  // double 5.79 (5.12), float 3.20 (2.86).
  template <typename Z>
  static Sums grouped_chunk_sums(Z& zt, int n, const Scalar* w) noexcept {
    using Lane = Eigen::Array<Scalar, L, 1>;
    for (int g = 0; g < n; g += L) {
      std::array<Lane, Dim> x;
      for (int d = 0; d < Dim; ++d) x[std::size_t(d)] = zt.col(kCoordinateTerm[std::size_t(d)]).template segment<L>(g);
      std::array<Lane, K> z;
      basis_lanes(x, z, std::make_integer_sequence<int, K>());
      for (int a = 0; a < K - 1; ++a)
        if (!is_coordinate_term(a)) zt.col(a).template segment<L>(g) = z[std::size_t(a)];
    }
    Sums s;
    moment_groups(zt, n, w, s, std::make_integer_sequence<int, (M + kGroup - 1) / kGroup>());
    return s;
  }

  static constexpr bool is_coordinate_term(int a) noexcept {
    for (int d = 0; d < Dim; ++d)
      if (kCoordinateTerm[std::size_t(d)] == a) return true;
    return false;
  }

  template <typename Z, int... q>
  static void moment_groups(const Z& zt, int n, const Scalar* w, Sums& s, std::integer_sequence<int, q...>) noexcept {
    (moment_group<q * kGroup>(zt, n, w, s,
                              std::make_integer_sequence<int, (M - q * kGroup < kGroup ? M - q * kGroup : kGroup)>()),
     ...);
  }

  template <int m0, typename Z, int... j>
  static void moment_group(const Z& zt, int n, const Scalar* w, Sums& s, std::integer_sequence<int, j...>) noexcept {
    using Lane = Eigen::Array<Scalar, L, 1>;
    std::array<Lane, sizeof...(j)> acc;
    for (auto& a : acc) a.setZero();
    if (w) {
      for (int g = 0; g < n; g += L) {
        const StoredTerms<Z> z{zt, g, nullptr};
        const Lane wl = Eigen::Map<const Lane>(w + g);
        const StoredTerms<Z> wz{zt, g, &wl};
        ((acc[std::size_t(j)] += lane_moment<m0 + j>(wz, z)), ...);
      }
    } else {
      for (int g = 0; g < n; g += L) {
        const StoredTerms<Z> z{zt, g, nullptr};
        ((m0 + j == M - 1 ? void() : void(acc[std::size_t(j)] += lane_moment<m0 + j>(z, z))), ...);
      }
    }
    ((s[std::size_t(m0 + j)] = m0 + j == M - 1 && !w ? Scalar(n) : acc[std::size_t(j)].sum()), ...);
  }

  // The block path for kOnePass + 1 to kTwoPasses moments: two passes over the chunk, the first
  // half of the moments and then the rest, each forming the basis in registers again.
  template <typename X>
  static Sums two_pass_chunk_sums(const X& xt, int n, const Scalar* w) noexcept {
    constexpr int G = (M + 1) / 2;
    Sums s;
    basis_pass<0>(xt, n, w, s, std::make_integer_sequence<int, G>());
    basis_pass<G>(xt, n, w, s, std::make_integer_sequence<int, M - G>());
    return s;
  }

  // Moments m0 .. m0 + sizeof...(j) - 1 of the chunk, in one pass forming the basis. Without
  // weights the constant moment is the number of samples, n, exactly: no lane sum for it (with
  // one, the 2-D sphere in float kept a lane sum on the stack in one build; the same bits
  // either way).
  template <int m0, typename X, int... j>
  static void basis_pass(const X& xt, int n, const Scalar* w, Sums& s, std::integer_sequence<int, j...>) noexcept {
    using Lane = Eigen::Array<Scalar, L, 1>;
    std::array<Lane, sizeof...(j)> acc;
    for (auto& a : acc) a.setZero();
    if (w) {
      for (int g = 0; g < n; g += L) {
        const std::array<Lane, K> z = chunk_basis(xt, g);
        const std::array<Lane, K> wz = weighted_lanes(w + g, z);
        ((acc[std::size_t(j)] += lane_moment<m0 + j>(wz, z)), ...);
      }
    } else {
      for (int g = 0; g < n; g += L) {
        const std::array<Lane, K> z = chunk_basis(xt, g);
        ((m0 + j == M - 1 ? void() : void(acc[std::size_t(j)] += lane_moment<m0 + j>(z, z))), ...);
      }
    }
    ((s[std::size_t(m0 + j)] = m0 + j == M - 1 && !w ? Scalar(n) : acc[std::size_t(j)].sum()), ...);
  }

  // The basis terms of the L samples at g, read from the stored rows only where lane_moment()
  // asks for them; with weights `wl`, the products w z_a that weighted_lanes() forms (w alone
  // for the constant).
  template <typename Z>
  struct StoredTerms {
    using Lane = Eigen::Array<Scalar, L, 1>;
    const Z& zt;
    int g;
    const Lane* wl;
    Lane operator[](std::size_t a) const noexcept {
      if (!wl) return zt.col(Eigen::Index(a)).template segment<L>(g);
      if (a == std::size_t(K - 1)) return *wl;
      return *wl * zt.col(Eigen::Index(a)).template segment<L>(g);
    }
  };

  // For each coordinate d, the basis term that is x_d alone (-1: none).
  static constexpr std::array<int, Dim> kCoordinateTerm = [] {
    std::array<int, Dim> c{};
    for (int d = 0; d < Dim; ++d) {
      c[std::size_t(d)] = -1;
      for (int a = 0; a < K; ++a) {
        const BasisTerm& t = Alg::basis_terms[std::size_t(a)];
        if (t.count == 1 && t.m[0].i == d && t.m[0].j < 0) c[std::size_t(d)] = a;
      }
    }
    return c;
  }();
  static constexpr bool kCoordinatesAreTerms = [] {
    for (int d = 0; d < Dim; ++d)
      if (kCoordinateTerm[std::size_t(d)] < 0) return false;
    return true;
  }();

  // The counted constant moment of add_unit()'s samples into the sums.
  void settle_units() noexcept {
    if constexpr (kUnitPath) {
      part_[std::size_t(M - 1)] += Scalar(units_);
      weighted_ += units_;
      units_ = 0;
    }
  }

  void fold() noexcept {
    for (int m = 0; m < M; ++m) {
      total_[std::size_t(m)] += part(m);
    }
    part_.fill(Scalar(0));
    in_part_ = 0;
  }

  // Moment m's partial sum, over the banks.
  Scalar part(int m) const noexcept {
    Scalar v = part_[std::size_t(m)];
    if constexpr (Banks == 2) v += part_[std::size_t(Stride + m)];
    return v;
  }

  static constexpr int Groups = (M + LA - 1) / LA;
  // Banks of partial sums that add_unit() alternates between, sample by sample: each packet's
  // sum is a chain through memory from one add() to the next (a load forwarded from the last
  // store, an add, a store), which binds when a sample has few packets; two banks give each
  // chain two samples' time. Every 2-D model has two (they gained, once the bank's offset is a
  // shift, Stride, and x is formed packed, centred()); 3-D models have one (the 3-D sphere lost
  // with two). Without SIMD (LA = 1, a bare-metal target: in order, no forwarding chain to
  // hide) one bank.
  static constexpr int Banks = LA > 1 && Dim == 2 ? 2 : 1;
  // Elements from one bank to the next: the packets, padded to 16 elements when there are two
  // banks (every 2-D model has at most 16 moments), so that the bank's offset is a shift of the
  // counter's low bit.
  static constexpr int Stride = Banks == 2 ? 16 : Groups * LA;
  static_assert(Stride >= Groups * LA, "magcal: a bank holds every packet");
  // Padded to whole packets of LA (the padding stays zero) and aligned to one; first, so that
  // the alignment costs no padding before it. Bank b at b * Stride.
  alignas(sizeof(Scalar) * LA) std::array<Scalar, Banks * Stride> part_;
  Sums total_;
  int in_part_ = 0;  // samples of add() and add_sums() in part_ (add_unit()'s close on units_)
  std::int64_t units_ = 0;     // add_unit()'s samples, their constant moment not in the sums
  std::int64_t weighted_ = 0;  // the other samples of positive weight
};

}  // namespace magcal::detail
