// magcal: a fixed-capacity store of magnetometer samples that keeps them spread over the sphere
// (3-D) or circle (2-D), for embedded targets that want the maximum-likelihood refinement
// (refine.hpp) without keeping every sample.
//
// Every sample is filed in an equal-area cell of the direction from the buffer's centre to it
// (the 72 cells of diagnostics.hpp in 3-D, 36 sectors in 2-D). Until the buffer is full every
// sample is kept. Once it is full, a new sample replaces the oldest sample of the most crowded
// cell, or of its own cell when that one is at least as crowded: the cells then fill evenly
// however long the sensor dwells in one attitude, and within a cell the newest samples stay. The
// centre is the mean of the stored samples, refreshed every `Capacity` additions (the cells are
// then re-filed); for a cap of directions the mean is not the ellipsoid's centre, but the cells
// only need to tell the directions apart, not to be equal in area about the true centre. A
// calibration's hard iron, once known, can be given with recenter(). Fixed size, no heap;
// `samples()` is a view that refine() and the batch fits take directly.
#pragma once

#include "magcal/fit/diagnostics.hpp"

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace magcal {

template <typename Scalar_, int Dim_, int Capacity_>
class SampleBuffer {
  static_assert(Dim_ == 2 || Dim_ == 3, "magcal: Dim must be 2 or 3");
  static_assert(std::is_floating_point<Scalar_>::value, "magcal: Scalar must be floating point");
  static_assert(Capacity_ >= 16, "magcal: a SampleBuffer needs room for at least 16 samples");

 public:
  using Scalar = Scalar_;
  static constexpr int Dim = Dim_;
  static constexpr int Capacity = Capacity_;
  static constexpr int Cells = Dim == 3 ? 72 : 36;
  using Vector = Eigen::Matrix<Scalar, Dim, 1>;
  using Storage = Eigen::Matrix<Scalar, Dim, Capacity>;

  SampleBuffer() noexcept { reset(); }

  void reset() noexcept {
    size_ = 0;
    seen_ = 0;
    since_recenter_ = 0;
    center_.setZero();
    has_center_ = false;
    fixed_center_ = false;
    count_.fill(0);
  }

  /// Offers a reading (sensor frame, data's unit). Returns false, and stores nothing, for a
  /// non-finite one.
  bool add(const Vector& h) noexcept {
    if (!h.allFinite()) return false;
    ++seen_;
    if (!has_center_) {
      center_ = h;
      has_center_ = true;
    }
    const int c = cell(h);
    int slot = -1;
    if (size_ < Capacity) {
      slot = size_++;
    } else {
      int crowded = 0;
      for (int k = 1; k < Cells; ++k)
        if (count_[std::size_t(k)] > count_[std::size_t(crowded)]) crowded = k;
      const int from = count_[std::size_t(c)] >= count_[std::size_t(crowded)] ? c : crowded;
      slot = oldest_in(from);
      --count_[std::size_t(from)];
    }
    data_.col(slot) = h;
    cell_[std::size_t(slot)] = static_cast<std::uint8_t>(c);
    stamp_[std::size_t(slot)] = seen_;
    ++count_[std::size_t(c)];
    if (!fixed_center_ && ++since_recenter_ >= Capacity) {
      since_recenter_ = 0;
      refile(data_.leftCols(size_).rowwise().mean());
    }
    return true;
  }

  /// Files the stored samples again about `center` (e.g. a calibration's hard iron) and keeps it
  /// from then on (the automatic centre is not used again until reset()).
  void recenter(const Vector& center) noexcept {
    fixed_center_ = true;
    refile(center);
  }

  /// The stored samples, one per column (a view; valid until the next add()).
  Eigen::Block<const Storage, Dim, Eigen::Dynamic, true> samples() const noexcept {
    return data_.leftCols(size_);
  }
  int size() const noexcept { return size_; }
  std::int64_t seen() const noexcept { return seen_; }
  const Vector& center() const noexcept { return center_; }
  /// Cells holding at least one stored sample.
  int cells_occupied() const noexcept {
    int n = 0;
    for (int k = 0; k < Cells; ++k) n += count_[std::size_t(k)] > 0 ? 1 : 0;
    return n;
  }

 private:
  int cell(const Vector& h) const noexcept {
    Vector d = h - center_;
    const Scalar n = d.norm();
    if (!(n > Scalar(0))) return 0;
    return detail::cell_of<Scalar, Dim>(Vector(d / n));
  }
  int oldest_in(int c) const noexcept {
    int best = -1;
    std::int64_t stamp = std::numeric_limits<std::int64_t>::max();
    for (int k = 0; k < size_; ++k)
      if (cell_[std::size_t(k)] == c && stamp_[std::size_t(k)] < stamp) {
        stamp = stamp_[std::size_t(k)];
        best = k;
      }
    return best;
  }
  void refile(const Vector& center) noexcept {
    center_ = center;
    has_center_ = true;
    count_.fill(0);
    for (int k = 0; k < size_; ++k) {
      const int c = cell(data_.col(k));
      cell_[std::size_t(k)] = static_cast<std::uint8_t>(c);
      ++count_[std::size_t(c)];
    }
  }

  Storage data_;
  std::array<std::uint8_t, Capacity> cell_{};
  std::array<std::int64_t, Capacity> stamp_{};
  std::array<int, Cells> count_{};
  Vector center_;
  int size_ = 0;
  int since_recenter_ = 0;
  std::int64_t seen_ = 0;
  bool has_center_ = false;
  bool fixed_center_ = false;
};

}  // namespace magcal
