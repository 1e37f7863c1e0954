// magcal: which part of a log is the calibration. A log often holds readings from before a
// disturbance was attached (or after it was removed) beside the span the calibration is for, and
// a fit over both fits neither. The distortion is constant over a segment; where it changes (a
// magnet attached, a battery moved, a motor switched on) the field magnitude |h| jumps in its
// level or in its spread. find_segments() cuts the log there; calibration_window() picks the
// segment with the most motion among those a fit accepts, and grows its window over the readings
// that lie on the same ellipsoid (e.g. the seconds at rest after a magnet was attached and before
// the motion began), stopping where they leave it.
//
// The boundary test compares two windows of `window_s` seconds on either side of a candidate
// time: a boundary where the spread (standard deviation of |h|) differs by more than
// `spread_ratio`, or the level (mean of |h|) by more than `level_z` pooled spreads. Spreads are
// floored at the sensor's noise (the median of |h|'s successive differences, robust to motion),
// so that two windows at rest compare by their noise. Boundaries closer than `window_s` keep the
// stronger. The motion of a segment is the angle its field direction turns, counted in steps of
// at least `min_turn_deg` (and 5 times the median turn between successive readings, so noise at
// rest counts for little; at most 30 degrees): a segment at rest turns ~0 degrees however long
// it lasts.
//
// Batch code: allocates (the magnitudes, the segment list); not for the streaming path.
#pragma once

#include "magcal/core/status.hpp"
#include "magcal/fit/two_step.hpp"
#include "magcal/models/full.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

namespace magcal {

/// Options of find_segments() and calibration_window(); times in seconds.
struct SegmentOptions {
  double window_s = 2.0;      ///< length of each of the two windows a boundary test compares
  double step_s = 0.05;       ///< candidate boundaries every step_s
  double spread_ratio = 4.0;  ///< a boundary: the spread of |h| changes by more than this factor
  double level_z = 4.0;       ///< ... or its level by more than this many pooled spreads
  double min_turn_deg = 5.0;  ///< the motion is counted in turns of at least this
  Eigen::Index min_window_samples = 10;  ///< a window with fewer readings tests nothing
  /// calibration_window(): a neighbouring segment, or a block of readings at the window's edge,
  /// joins when the median of its |(|W (h - b)| - R)| under the fit is at most this many times
  /// the fit's own (or the noise's).
  double grow_ratio = 4.0;
  double block_s = 0.25;  ///< calibration_window(): the window grows by blocks this long
  /// calibration_window(): a segment that turns less than this is not a candidate (a noise
  /// cloud at rest is fitted by a small ellipsoid of its own, which a fit reports as Ok).
  double min_segment_turn_deg = 180.0;
};

/// A run of readings [begin, end) (indices of the input) with one distortion.
struct Segment {
  Eigen::Index begin = 0, end = 0;
  double t0 = 0, t1 = 0;   ///< time of the first and the last reading
  double turn_deg = 0;     ///< the angle the field direction turns over it (motion)
  bool fit_ok = false;     ///< calibration_window(): the full model's fit of it alone is Ok
  bool chosen = false;     ///< calibration_window(): overlaps the window
};

/// Result of find_segments() / calibration_window().
struct SegmentResult {
  Status status = Status::TooFewSamples;
  const char* reason = "";        ///< why, when not Ok (static text)
  std::vector<Segment> segments;  ///< in time order, covering every reading
  double noise = 0;               ///< the floor of the spreads (data's unit)
  double boundary_turn_deg = 0;   ///< the turn step the motion was counted in
  /// calibration_window(): the chosen window, readings [begin, end), times [t0, t1].
  Eigen::Index begin = 0, end = 0;
  double t0 = 0, t1 = 0;
  bool ok() const noexcept { return status == Status::Ok; }
};

namespace detail {

template <typename Derived, typename Derived2>
double angle_between(const Eigen::MatrixBase<Derived>& a, const Eigen::MatrixBase<Derived2>& b) {
  const double dot = a.dot(b);
  double cross = 0;
  if constexpr (Derived::RowsAtCompileTime == 3) {
    cross = a.cross(b).norm();
  } else {
    cross = std::abs(a(0) * b(1) - a(1) * b(0));
  }
  return std::atan2(cross, dot);
}

inline double median_of(std::vector<double>& v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace detail

/// Cuts a log into segments of constant distortion (see the file's comment). `samples`: one
/// reading per column; `times`: seconds, strictly increasing, one per reading. A log shorter
/// than two windows is one segment. Not Ok: TooFewSamples (fewer than 2 readings or sizes
/// differ), NonFiniteInput, InvalidOption, Degenerate (times not increasing).
template <typename Scalar, int Dim>
SegmentResult find_segments(const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
                            const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>& times,
                            const SegmentOptions& o = {}) {
  static_assert(Dim == 2 || Dim == 3, "magcal: Dim must be 2 or 3");
  SegmentResult out;
  const Eigen::Index n = samples.cols();
  if (n < 2 || times.size() != n) {
    out.reason = n < 2 ? "fewer than 2 readings" : "times and readings differ in number";
    return out;
  }
  if (!(o.window_s > 0 && std::isfinite(o.window_s)) || !(o.step_s > 0 && std::isfinite(o.step_s)) ||
      !(o.spread_ratio > 1 && std::isfinite(o.spread_ratio)) ||
      !(o.level_z > 0 && std::isfinite(o.level_z)) ||
      !(o.min_turn_deg > 0 && o.min_turn_deg < 180) || o.min_window_samples < 2 ||
      !(o.grow_ratio >= 1 && std::isfinite(o.grow_ratio)) ||
      !(o.block_s > 0 && std::isfinite(o.block_s)) ||
      !(o.min_segment_turn_deg >= 0 && std::isfinite(o.min_segment_turn_deg))) {
    out.status = Status::InvalidOption;
    out.reason = "a segment option is out of range (window_s, step_s, level_z, block_s > 0; "
                 "spread_ratio > 1; min_turn_deg in (0, 180); min_window_samples >= 2; "
                 "grow_ratio >= 1; min_segment_turn_deg >= 0)";
    return out;
  }
  if (!samples.allFinite() || !times.allFinite()) {
    out.status = Status::NonFiniteInput;
    out.reason = "a reading or a time is NaN or infinite";
    return out;
  }
  for (Eigen::Index k = 1; k < n; ++k)
    if (!(times(k) > times(k - 1))) {
      out.status = Status::Degenerate;
      out.reason = "the times do not increase";
      return out;
    }

  // Times not in seconds (ms, us) or a sparse log: a window would hold too few readings, and
  // a block one; say so rather than cut or grow on single readings.
  {
    std::vector<double> dt(static_cast<std::size_t>(n - 1));
    for (Eigen::Index k = 1; k < n; ++k) dt[static_cast<std::size_t>(k - 1)] = static_cast<double>(times(k) - times(k - 1));
    const double median_dt = detail::median_of(dt);
    if (median_dt * static_cast<double>(o.min_window_samples) > o.window_s) {
      out.status = Status::Degenerate;
      out.reason = "the readings are too sparse for the segment windows (fewer than "
                   "min_window_samples per window_s): are the times in seconds?";
      return out;
    }
  }
  // Magnitudes about their mean (the windows' sums then lose nothing to cancellation), and
  // prefix sums of them and their squares.
  std::vector<double> r(static_cast<std::size_t>(n));
  double mean = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    r[static_cast<std::size_t>(k)] = static_cast<double>(samples.col(k).norm());
    mean += r[static_cast<std::size_t>(k)];
  }
  mean /= static_cast<double>(n);
  std::vector<double> s1(static_cast<std::size_t>(n) + 1, 0.0), s2(static_cast<std::size_t>(n) + 1, 0.0);
  for (std::size_t k = 0; k < r.size(); ++k) {
    const double d = r[k] - mean;
    s1[k + 1] = s1[k] + d;
    s2[k + 1] = s2[k] + d * d;
  }
  // The noise floor: median successive difference of |h| (a Gaussian's sigma is it / 0.954),
  // and at least 1e-3 of the mean magnitude (a quantised sensor at rest can repeat itself).
  // The turn step: 5 times the median angle between successive readings, at least min_turn_deg.
  {
    std::vector<double> d(static_cast<std::size_t>(n - 1)), a(static_cast<std::size_t>(n - 1));
    for (Eigen::Index k = 1; k < n; ++k) {
      d[static_cast<std::size_t>(k - 1)] = std::abs(r[static_cast<std::size_t>(k)] - r[static_cast<std::size_t>(k - 1)]);
      a[static_cast<std::size_t>(k - 1)] =
          detail::angle_between(samples.col(k).template cast<double>(), samples.col(k - 1).template cast<double>());
    }
    out.noise = std::max({detail::median_of(d) / 0.954, 1e-3 * (mean + s1[static_cast<std::size_t>(n)] / double(n)),
                          std::numeric_limits<double>::min()});
    // (At most 30 degrees: a log of unrelated attitudes, or a fast turn at a low rate, turns
    // by tens of degrees between readings, and each of them counts.)
    out.boundary_turn_deg = std::min(30.0, std::max(o.min_turn_deg, 5.0 * detail::median_of(a) * 180.0 / 3.14159265358979323846));
  }

  // Candidate boundaries and their scores (>= 1: a boundary).
  struct Candidate {
    double t;
    Eigen::Index index;  // first reading at or after t
    double score;
  };
  std::vector<Candidate> cands;
  const double t_first = static_cast<double>(times(0)), t_last = static_cast<double>(times(n - 1));
  const auto window_stats = [&](Eigen::Index i, Eigen::Index j, double& mu, double& sd) {
    const double m = static_cast<double>(j - i);
    mu = (s1[static_cast<std::size_t>(j)] - s1[static_cast<std::size_t>(i)]) / m;
    const double var = (s2[static_cast<std::size_t>(j)] - s2[static_cast<std::size_t>(i)]) / m - mu * mu;
    sd = std::max(std::sqrt(std::max(var, 0.0)), out.noise);
  };
  // Candidates at readings' times, at least step_s apart (at most N of them, whatever the
  // times' magnitude: a float step could stall on epoch microseconds).
  Eigen::Index i0 = 0, i1 = 0, i2 = 0;
  const double log_ratio = std::log(o.spread_ratio);
  for (Eigen::Index k = 0; k < n;) {
    const double c = static_cast<double>(times(k));
    if (c - t_first >= o.window_s && c <= t_last - o.window_s) {
      while (i0 < n && static_cast<double>(times(i0)) < c - o.window_s) ++i0;
      i1 = k;
      while (i2 < n && static_cast<double>(times(i2)) < c + o.window_s) ++i2;
      if (i1 - i0 >= o.min_window_samples && i2 - i1 >= o.min_window_samples) {
        double m1, sd1, m2, sd2;
        window_stats(i0, i1, m1, sd1);
        window_stats(i1, i2, m2, sd2);
        const double spread = std::abs(std::log(sd1 / sd2)) / log_ratio;
        const double level = std::abs(m1 - m2) / std::sqrt(0.5 * (sd1 * sd1 + sd2 * sd2)) / o.level_z;
        cands.push_back({c, i1, std::max(spread, level)});
      }
    }
    const Eigen::Index from = k;
    while (k < n && static_cast<double>(times(k)) < c + o.step_s) ++k;
    if (k == from) ++k;
  }
  // The strongest boundaries first; a candidate within window_s of a stronger cut is the same
  // change (marked: the candidates are in time order, so a cut blocks a run of them).
  std::vector<std::size_t> order(cands.size());
  for (std::size_t c = 0; c < order.size(); ++c) order[c] = c;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return cands[a].score > cands[b].score; });
  std::vector<bool> blocked(cands.size(), false);
  std::vector<Candidate> cuts;
  for (const std::size_t c : order) {
    if (!(cands[c].score >= 1)) break;
    if (blocked[c]) continue;
    cuts.push_back(cands[c]);
    for (std::size_t q = c; q < cands.size() && cands[q].t - cands[c].t < o.window_s; ++q) blocked[q] = true;
    for (std::size_t q = c; q-- > 0 && cands[c].t - cands[q].t < o.window_s;) blocked[q] = true;
  }
  std::sort(cuts.begin(), cuts.end(), [](const Candidate& a, const Candidate& b) { return a.t < b.t; });

  Eigen::Index begin = 0;
  const double step = out.boundary_turn_deg * 3.14159265358979323846 / 180.0;
  for (std::size_t s = 0; s <= cuts.size(); ++s) {
    const Eigen::Index end = s < cuts.size() ? cuts[s].index : n;
    if (end <= begin) continue;
    Segment seg;
    seg.begin = begin;
    seg.end = end;
    seg.t0 = static_cast<double>(times(begin));
    seg.t1 = static_cast<double>(times(end - 1));
    Eigen::Index anchor = begin, turns = 0;
    for (Eigen::Index k = begin + 1; k < end; ++k)
      if (detail::angle_between(samples.col(k).template cast<double>(), samples.col(anchor).template cast<double>()) > step) {
        ++turns;
        anchor = k;
      }
    seg.turn_deg = static_cast<double>(turns) * out.boundary_turn_deg;
    out.segments.push_back(seg);
    begin = end;
  }
  out.begin = 0;
  out.end = n;
  out.t0 = t_first;
  out.t1 = t_last;
  out.status = Status::Ok;
  return out;
}

/// The calibration window of a log: find_segments(), then, for the segment with the most motion
/// whose middle half (else whole) has an Ok fit (the full model's two-step fit, `fit_options`),
/// that fit's window grown outward a block of `block_s` seconds at a time while the block's
/// readings lie on the fit's ellipsoid (median of |(|W (h - b)| - R)| at most grow_ratio times
/// the fit's own, or the noise's), across segment boundaries: it takes in the seconds at rest after a
/// magnet was attached and stops within a block of where it was removed, which the boundary
/// test (two windows of window_s) places only to within a window. Not Ok: as find_segments(),
/// or Degenerate when no segment that turns by min_segment_turn_deg has an Ok fit.
template <typename Scalar, int Dim>
SegmentResult calibration_window(const Eigen::Ref<const Eigen::Matrix<Scalar, Dim, Eigen::Dynamic>>& samples,
                                 const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>& times,
                                 const SegmentOptions& o = {},
                                 const TwoStepOptions<Scalar>& fit_options = {}) {
  SegmentResult out = find_segments<Scalar, Dim>(samples, times, o);
  if (!out.ok()) return out;
  auto& segs = out.segments;
  const Eigen::Index n = samples.cols();
  TwoStep<Scalar, Dim, model::Full> solver;
  const auto fit_range = [&](Eigen::Index b, Eigen::Index e) {
    return solver.fit(samples.middleCols(b, e - b), fit_options);
  };
  // Neighbours of one distortion are joined: from the segment with the most motion (a fit that
  // is Ok, min_segment_turn_deg of turn), each neighbour whose readings lie on its fit (median
  // |(|W (h - b)| - R)| at most grow_ratio times the segment's own, or the noise's) is taken
  // in and the fit made again; then the next segment left. The boundary test also cuts where
  // slow motion moves the magnitude's level (a window sees few attitudes); a neighbour's own
  // fit is not the test (a noise cloud at rest is fitted by a tiny ellipsoid of its own).
  std::vector<double> abs_res;
  using Fit = FitResult<Scalar, Dim, model::Full>;
  const auto median_residual = [&](const Fit& f, Eigen::Index b, Eigen::Index end) {
    abs_res.clear();
    for (Eigen::Index k = b; k < end; ++k)
      abs_res.push_back(std::abs(static_cast<double>(f.calibration.apply(samples.col(k)).norm() - f.field_strength)));
    return detail::median_of(abs_res);
  };
  std::vector<bool> done(segs.size(), false);
  for (;;) {
    std::size_t ref = segs.size();
    for (std::size_t s = 0; s < segs.size(); ++s)
      if (!done[s] && segs[s].turn_deg >= o.min_segment_turn_deg &&
          (ref == segs.size() || segs[s].turn_deg > segs[ref].turn_deg))
        ref = s;
    if (ref == segs.size()) break;
    done[ref] = true;
    Fit f = fit_range(segs[ref].begin, segs[ref].end);
    if (!f.ok()) continue;
    // The fit is made again when the segment has grown by a quarter since it was made, and a
    // neighbour refused is tested again only under a new fit: O(N log N) in all, not O(N S).
    Eigen::Index fitted = segs[ref].end - segs[ref].begin, version = 0;
    double limit = o.grow_ratio * std::max(median_residual(f, segs[ref].begin, segs[ref].end), 0.6745 * out.noise);
    std::vector<Eigen::Index> refused(segs.size(), -1);
    for (bool grew = true; grew;) {
      grew = false;
      for (const bool left : {true, false}) {
        if (left ? ref == 0 : ref + 1 >= segs.size()) continue;
        const std::size_t nb = left ? ref - 1 : ref + 1;
        if (refused[nb] == version) continue;
        if (median_residual(f, segs[nb].begin, segs[nb].end) > limit) {
          refused[nb] = version;
          continue;
        }
        const std::size_t keep = left ? nb : ref;
        segs[keep].begin = std::min(segs[ref].begin, segs[nb].begin);
        segs[keep].end = std::max(segs[ref].end, segs[nb].end);
        segs[keep].t0 = std::min(segs[ref].t0, segs[nb].t0);
        segs[keep].t1 = std::max(segs[ref].t1, segs[nb].t1);
        segs[keep].turn_deg = segs[ref].turn_deg + segs[nb].turn_deg;
        const std::size_t gone = left ? ref : nb;
        segs.erase(segs.begin() + static_cast<std::ptrdiff_t>(gone));
        done.erase(done.begin() + static_cast<std::ptrdiff_t>(gone));
        refused.erase(refused.begin() + static_cast<std::ptrdiff_t>(gone));
        ref = keep;
        done[ref] = true;
        const Eigen::Index size = segs[ref].end - segs[ref].begin;
        if (4 * size >= 5 * fitted) {
          const Fit g = fit_range(segs[ref].begin, segs[ref].end);
          if (g.ok()) {
            f = g;
            limit = o.grow_ratio * std::max(median_residual(f, segs[ref].begin, segs[ref].end), 0.6745 * out.noise);
            ++version;
          }
          fitted = size;
        }
        grew = true;
        break;
      }
    }
  }
  std::vector<std::size_t> by_motion(segs.size());
  for (std::size_t s = 0; s < segs.size(); ++s) by_motion[s] = s;
  std::stable_sort(by_motion.begin(), by_motion.end(),
                   [&](std::size_t a, std::size_t b) { return segs[a].turn_deg > segs[b].turn_deg; });
  for (auto& seg : segs) seg.fit_ok = fit_range(seg.begin, seg.end).ok();
  for (const std::size_t s : by_motion) {
    if (segs[s].turn_deg < o.min_segment_turn_deg) break;
    const Eigen::Index len = segs[s].end - segs[s].begin;
    Eigen::Index lo = segs[s].begin + len / 4, hi = segs[s].end - len / 4;
    auto fit = fit_range(lo, hi);
    if (!fit.ok()) {
      lo = segs[s].begin;
      hi = segs[s].end;
      fit = fit_range(lo, hi);
    }
    if (!fit.ok()) continue;
    // Median absolute residuals: a spike in a block does not stop the growth, a block most of
    // whose readings have left the ellipsoid does.
    const double limit = o.grow_ratio * std::max(median_residual(fit, lo, hi), 0.6745 * out.noise);
    const auto consistent = [&](Eigen::Index b, Eigen::Index end) { return median_residual(fit, b, end) <= limit; };
    // Blocks of block_s, and of at least min_window_samples readings (a median of a few).
    while (lo > 0) {  // the block of readings in [t(lo) - block_s, t(lo))
      Eigen::Index b = lo - 1;
      while (b > 0 && (static_cast<double>(times(b - 1)) >= static_cast<double>(times(lo)) - o.block_s ||
                       lo - b < o.min_window_samples))
        --b;
      if (!consistent(b, lo)) break;
      lo = b;
    }
    while (hi < n) {  // the block in (t(hi - 1), t(hi - 1) + block_s]
      Eigen::Index e = hi + 1;
      while (e < n && (static_cast<double>(times(e)) <= static_cast<double>(times(hi - 1)) + o.block_s ||
                       e - hi < o.min_window_samples))
        ++e;
      if (!consistent(hi, e)) break;
      hi = e;
    }
    for (auto& seg : segs) seg.chosen = seg.begin < hi && seg.end > lo;
    out.begin = lo;
    out.end = hi;
    out.t0 = static_cast<double>(times(lo));
    out.t1 = static_cast<double>(times(hi - 1));
    return out;
  }
  out.status = Status::Degenerate;
  out.reason = "no segment of the log turns enough (min_segment_turn_deg) and has a calibration "
               "fit that is Ok: the sensor was not moved enough";
  return out;
}

}  // namespace magcal
