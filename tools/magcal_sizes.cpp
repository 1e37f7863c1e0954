// magcal_sizes: prints sizeof and alignof of each estimator and filter object, in bytes, as a
// Markdown table (the figures of docs/reliability.md). Built with the embedded profile's flags
// (-fno-exceptions -fno-rtti) by tests/reliability.cmake, and run as a CTest test so that the
// table of every build, native or cross, is in its log.
#include <magcal/baseline/ekf.hpp>
#include <magcal/magcal.hpp>

#include <cstdio>

namespace {
template <typename T>
void row(const char* name) {
  std::printf("| `%s` | %zu | %zu |\n", name, sizeof(T), alignof(T));
}
}  // namespace

int main() {
  std::printf("target: %zu-bit pointers, sizeof(long double) %zu\n\n", 8 * sizeof(void*),
              sizeof(long double));
  std::printf("| type | sizeof (bytes) | alignof |\n|---|---:|---:|\n");
  row<magcal::TwoStepAccumulator2f>("TwoStepAccumulator2f");
  row<magcal::TwoStepAccumulator2d>("TwoStepAccumulator2d");
  row<magcal::TwoStepAccumulator3f>("TwoStepAccumulator3f");
  row<magcal::TwoStepAccumulator3d>("TwoStepAccumulator3d");
  row<magcal::TwoStep2f>("TwoStep2f (batch workspace)");
  row<magcal::TwoStep2d>("TwoStep2d (batch workspace)");
  row<magcal::TwoStep3f>("TwoStep3f (batch workspace)");
  row<magcal::TwoStep3d>("TwoStep3d (batch workspace)");
  row<magcal::Ekf2f>("Ekf2f");
  row<magcal::Ekf2d>("Ekf2d");
  row<magcal::Ekf3f>("Ekf3f");
  row<magcal::Ekf3d>("Ekf3d");
  row<magcal::FitResult<float, 3>>("FitResult<float, 3>");
  row<magcal::FitResult<double, 3>>("FitResult<double, 3>");
  row<magcal::Calibration3f>("Calibration3f");
  row<magcal::Calibration3d>("Calibration3d");
  return 0;
}
