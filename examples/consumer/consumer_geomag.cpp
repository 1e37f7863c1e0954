// Uses the installed magcal::geomag and its installed model files.
#include <magcal/geomag/geomag.hpp>

#include <cmath>
#include <cstdio>

int main() {
  // NOAA's WMM2025 test value: 2025.0, height 0, 80 N 0 E: F = 55178.5 nT.
  const auto ref = magcal::MagneticReference::load(magcal::FieldModel::Wmm2025);
  if (!ref) {
    std::printf("consumer_geomag: %s\n", ref.message().c_str());
    return 1;
  }
  const auto f = ref->field(80.0, 0.0, 0.0, 2025.0);
  if (!f) {
    std::printf("consumer_geomag: %s\n", f.message().c_str());
    return 1;
  }
  std::printf("consumer_geomag: F = %.1f nT\n", f->total);
  return std::abs(f->total - 55178.5) < 0.06 ? 0 : 1;
}
