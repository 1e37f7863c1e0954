// magcal internals: the distinct moments behind a model's Gram matrix: which products of basis
// terms are the same moment of the readings, and the map from the moments back to the Gram.
//
// The Gram matrix G = sum w z z' of a model's basis z(x) holds K (K + 1) / 2 products z_a z_b,
// but many are the same moment of the readings: with the axis basis [x_i^2, x_i, 1], the entry
// (x_i^2, 1) and the entry (x_i, x_i) are both sum w x_i^2. The distinct moments are counted
// from the basis itself, written as polynomials in the centred reading x (each model's
// `basis_terms`):
//   axis  3-D 25 of 28 entries, 2-D 13 of 15 (the x_i^2 twice);
//   full  3-D 35 of 55 (every monomial of degree <= 4 in x, y, z), 2-D 15 of 21;
//   sphere 3-D 14 of 15, 2-D 9 of 10 (the entry (|x|^2, 1) is the sum of the x_i^2 moments).
// Each moment is summed once, as the product of a representative pair of basis terms (the first
// entry of G, in packed upper-triangle order, that is that moment); solve() assembles G from the
// moments through a small sparse map (an entry is one moment, or for the sphere's (|x|^2, 1) the
// sum of D of them).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace magcal::detail {

/// A monomial of degree <= 2 in the centred reading x: x_i x_j (i, j >= 0), x_i (j < 0) or 1
/// (i, j < 0).
struct Monomial {
  int i = -1;
  int j = -1;
};

/// A basis term as a sum of up to three monomials (coefficients 1): x_i x_j, x_i and 1 are one
/// monomial; the sphere's |x|^2 is D of them.
struct BasisTerm {
  int count = 0;
  std::array<Monomial, 3> m{};
};

constexpr BasisTerm monomial_term(int i = -1, int j = -1) {
  BasisTerm t;
  t.count = 1;
  t.m[0] = Monomial{i, j};
  return t;
}

constexpr BasisTerm squared_norm_term(int dim) {
  BasisTerm t;
  t.count = dim;
  for (int i = 0; i < dim; ++i) t.m[std::size_t(i)] = Monomial{i, i};
  return t;
}

constexpr bool is_constant_term(const BasisTerm& t) {
  return t.count == 1 && t.m[0].i < 0 && t.m[0].j < 0;
}

/// A polynomial of degree <= 4 in x (at most 3 x 3 monomials): monomial codes (sum of 5^i over
/// the variables of the monomial, with multiplicity: unique since degrees are < 5), ascending,
/// with integer coefficients.
struct Polynomial {
  int n = 0;
  std::array<int, 9> code{};
  std::array<int, 9> coef{};
};

constexpr int monomial_code(const Monomial& m) {
  int c = 0;
  if (m.i >= 0) c += m.i == 0 ? 1 : (m.i == 1 ? 5 : 25);
  if (m.j >= 0) c += m.j == 0 ? 1 : (m.j == 1 ? 5 : 25);
  return c;
}

constexpr Polynomial product(const BasisTerm& a, const BasisTerm& b) {
  Polynomial p;
  for (int ia = 0; ia < a.count; ++ia)
    for (int ib = 0; ib < b.count; ++ib) {
      const int c = monomial_code(a.m[std::size_t(ia)]) + monomial_code(b.m[std::size_t(ib)]);
      int at = 0;
      while (at < p.n && p.code[std::size_t(at)] < c) ++at;
      if (at < p.n && p.code[std::size_t(at)] == c) {
        ++p.coef[std::size_t(at)];
        continue;
      }
      for (int k = p.n; k > at; --k) {
        p.code[std::size_t(k)] = p.code[std::size_t(k - 1)];
        p.coef[std::size_t(k)] = p.coef[std::size_t(k - 1)];
      }
      p.code[std::size_t(at)] = c;
      p.coef[std::size_t(at)] = 1;
      ++p.n;
    }
  return p;
}

constexpr bool same(const Polynomial& p, const Polynomial& q) {
  if (p.n != q.n) return false;
  for (int k = 0; k < p.n; ++k)
    if (p.code[std::size_t(k)] != q.code[std::size_t(k)] || p.coef[std::size_t(k)] != q.coef[std::size_t(k)])
      return false;
  return true;
}

/// The polynomial with the variables x_0 and x_1 swapped (codes ascending again).
constexpr Polynomial mirrored(const Polynomial& p) {
  Polynomial q;
  for (int k = 0; k < p.n; ++k) {
    const int c = p.code[std::size_t(k)];
    const int m = (c / 5) % 5 + 5 * (c % 5) + 25 * (c / 25);
    int at = q.n;
    while (at > 0 && q.code[std::size_t(at - 1)] > m) {
      q.code[std::size_t(at)] = q.code[std::size_t(at - 1)];
      q.coef[std::size_t(at)] = q.coef[std::size_t(at - 1)];
      --at;
    }
    q.code[std::size_t(at)] = m;
    q.coef[std::size_t(at)] = p.coef[std::size_t(k)];
    ++q.n;
  }
  return q;
}

/// One entry of the map from moments to the Gram: G(row, col) (+)= coef * moment; `assign` marks
/// the first term of an entry. Entries in packed upper-triangle order.
struct GramTerm {
  int row = 0;
  int col = 0;
  int moment = 0;
  int coef = 0;
  bool assign = false;
};

/// The moment layout of a basis of K terms: M distinct moments, moment m summed as the product
/// of basis terms a[m] and b[m] (a <= b), and T terms of the Gram map.
template <int K>
struct MomentPlan {
  static constexpr int Packed = K * (K + 1) / 2;
  int moments = 0;
  std::array<int, Packed> a{};
  std::array<int, Packed> b{};
  int terms = 0;
  std::array<GramTerm, 3 * Packed> map{};
};

/// `mirror_pairs` (2-D): each moment that swapping x_0 and x_1 maps onto another is followed by
/// that mirror (x^4, y^4; x^3, y^3; ...), then the moments that are their own mirror, the constant
/// last; otherwise (and the constant always last) in packed order of their first entry. In 2-D
/// a packet of add()'s partial sums then holds a moment and its mirror, which the compiler forms
/// as one product of packets of (x^2, y^2), (x, y) and shuffles of them (GCC's SLP vectoriser).
template <int K>
constexpr MomentPlan<K> make_moment_plan(const std::array<BasisTerm, K>& basis, bool mirror_pairs) {
  constexpr int Packed = K * (K + 1) / 2;
  MomentPlan<K> plan;
  // Single monomials that some entry is, with a coefficient of 1 (the moments a combination may
  // use), and the polynomial of each moment.
  std::array<int, Packed> single{};
  int singles = 0;
  std::array<Polynomial, Packed> moment_poly{};
  for (int i = 0; i < K; ++i)
    for (int j = i; j < K; ++j) {
      const Polynomial p = product(basis[std::size_t(i)], basis[std::size_t(j)]);
      if (p.n != 1 || p.coef[0] != 1) continue;
      bool seen = false;
      for (int s = 0; s < singles; ++s) seen = seen || single[std::size_t(s)] == p.code[0];
      if (!seen) single[std::size_t(singles++)] = p.code[0];
    }
  auto find_single = [&](int code) {
    for (int m = 0; m < plan.moments; ++m)
      if (moment_poly[std::size_t(m)].n == 1 && moment_poly[std::size_t(m)].coef[0] == 1 &&
          moment_poly[std::size_t(m)].code[0] == code)
        return m;
    return -1;
  };
  auto combination = [&](const Polynomial& p) {  // every monomial of p a single moment?
    if (p.n < 2) return false;
    for (int k = 0; k < p.n; ++k) {
      bool seen = false;
      for (int s = 0; s < singles; ++s) seen = seen || single[std::size_t(s)] == p.code[std::size_t(k)];
      if (!seen) return false;
    }
    return true;
  };
  // Moments, in packed order of their first entry.
  for (int i = 0; i < K; ++i)
    for (int j = i; j < K; ++j) {
      const Polynomial p = product(basis[std::size_t(i)], basis[std::size_t(j)]);
      if (combination(p)) continue;
      bool seen = false;
      for (int m = 0; m < plan.moments; ++m) seen = seen || same(moment_poly[std::size_t(m)], p);
      if (seen) continue;
      moment_poly[std::size_t(plan.moments)] = p;
      plan.a[std::size_t(plan.moments)] = i;
      plan.b[std::size_t(plan.moments)] = j;
      ++plan.moments;
    }
  if (mirror_pairs) {
    std::array<Polynomial, Packed> poly{};
    std::array<int, Packed> a{}, b{};
    std::array<bool, Packed> placed{};
    int n = 0;
    auto place = [&](int m) {
      poly[std::size_t(n)] = moment_poly[std::size_t(m)];
      a[std::size_t(n)] = plan.a[std::size_t(m)];
      b[std::size_t(n)] = plan.b[std::size_t(m)];
      placed[std::size_t(m)] = true;
      ++n;
    };
    for (int m = 0; m < plan.moments - 1; ++m) {  // the pairs (the constant, last, is its own)
      if (placed[std::size_t(m)]) continue;
      const Polynomial q = mirrored(moment_poly[std::size_t(m)]);
      if (same(q, moment_poly[std::size_t(m)])) continue;
      for (int r = m + 1; r < plan.moments; ++r)
        if (!placed[std::size_t(r)] && same(q, moment_poly[std::size_t(r)])) {
          place(m);
          place(r);
          break;
        }
    }
    for (int m = 0; m < plan.moments; ++m)  // the rest in order: the constant stays last
      if (!placed[std::size_t(m)]) place(m);
    for (int m = 0; m < plan.moments; ++m) {
      moment_poly[std::size_t(m)] = poly[std::size_t(m)];
      plan.a[std::size_t(m)] = a[std::size_t(m)];
      plan.b[std::size_t(m)] = b[std::size_t(m)];
    }
  }
  // The Gram map.
  for (int i = 0; i < K; ++i)
    for (int j = i; j < K; ++j) {
      const Polynomial p = product(basis[std::size_t(i)], basis[std::size_t(j)]);
      if (combination(p)) {
        for (int k = 0; k < p.n; ++k)
          plan.map[std::size_t(plan.terms++)] =
              GramTerm{i, j, find_single(p.code[std::size_t(k)]), p.coef[std::size_t(k)], k == 0};
        continue;
      }
      int m = 0;
      while (m < plan.moments && !same(moment_poly[std::size_t(m)], p)) ++m;
      plan.map[std::size_t(plan.terms++)] = GramTerm{i, j, m, 1, true};
    }
  return plan;
}

/// An entry of the Gram map as stored for run time (5 bytes, so that the map costs little
/// flash on a bare-metal target).
struct CompactGramTerm {
  std::uint8_t row, col, moment;
  std::int8_t coef;
  bool assign;
};

template <int T, int K>
constexpr std::array<CompactGramTerm, T> compact_map(const MomentPlan<K>& plan) {
  std::array<CompactGramTerm, T> out{};
  for (int t = 0; t < T; ++t) {
    const GramTerm& e = plan.map[std::size_t(t)];
    out[std::size_t(t)] = CompactGramTerm{std::uint8_t(e.row), std::uint8_t(e.col),
                                          std::uint8_t(e.moment), std::int8_t(e.coef), e.assign};
  }
  return out;
}

template <int M, int K>
constexpr std::array<std::uint8_t, M> compact_pairs(const MomentPlan<K>& plan, bool second) {
  std::array<std::uint8_t, M> out{};
  for (int m = 0; m < M; ++m) out[std::size_t(m)] = std::uint8_t(second ? plan.b[std::size_t(m)] : plan.a[std::size_t(m)]);
  return out;
}

/// The moment layout of an algebra (models/*.hpp provide `basis_terms`). `plan` is read in
/// constant expressions only; run-time loops use the compact tables.
template <typename Alg>
struct MomentLayout {
  static constexpr int K = Alg::K;
  // Mirror pairs (see make_moment_plan) in 2-D, but for the full model in float: its packets of
  // four mirrored moments measured slower, where every other 2-D model gained or kept its time
  // (the figures: the commit that chose this, and docs/results/).
  static constexpr bool kMirror =
      Alg::Dim == 2 && (sizeof(typename Alg::Scalar) == 8 || make_moment_plan<K>(Alg::basis_terms, false).moments <= 9);
  static constexpr MomentPlan<K> plan = make_moment_plan<K>(Alg::basis_terms, kMirror);
  static constexpr int M = plan.moments;
  static constexpr int T = plan.terms;
  static constexpr std::array<CompactGramTerm, T> map = compact_map<T, K>(plan);
  static constexpr std::array<std::uint8_t, M> first = compact_pairs<M, K>(plan, false);
  static constexpr std::array<std::uint8_t, M> second = compact_pairs<M, K>(plan, true);
  static constexpr int kConst = [] {
    for (int a = 0; a < K; ++a)
      if (is_constant_term(Alg::basis_terms[std::size_t(a)])) return a;
    return -1;
  }();
  static_assert(kConst == K - 1, "magcal: the constant must be the basis' last term");
  static_assert(plan.a[std::size_t(M - 1)] == K - 1 && plan.b[std::size_t(M - 1)] == K - 1,
                "magcal: the constant moment (the entry (1, 1), last in packed order) is the last");
};

}  // namespace magcal::detail
