// magcal's float streaming path on bare metal (issue 11, part 4): the accumulator's add() and
// solve() of one model, compiled and linked for a Cortex-M4F with newlib-nano, to show what the
// core pulls in. Built by scripts/baremetal.sh (one image per model: -DMAGCAL_BAREMETAL_MODEL=
// Axis, Full or Sphere), which checks that no printf-family function, no double-precision
// helper (__aeabi_d*, __aeabi_f2d, ...) and no heap function is linked (and links without the
// C++ runtime), and prints the image's flash and RAM.
//
// The readings come from a volatile buffer (a sensor driver's DMA target, say) and the result
// goes to a volatile one, so the compiler keeps the whole path. No OS: nosys.specs stubs.
#include <magcal/fit/two_step_accumulator.hpp>

#ifndef MAGCAL_BAREMETAL_MODEL
#define MAGCAL_BAREMETAL_MODEL Axis
#endif

namespace {
using Model = magcal::model::MAGCAL_BAREMETAL_MODEL;
using Accumulator = magcal::TwoStepAccumulator<float, 3, Model>;
Accumulator acc;  // in .bss: the figure of RAM the accumulator needs
}  // namespace

volatile float g_reading[3];
volatile float g_result[4];
volatile int g_status;

int main() {
  for (int k = 0; k < 1000; ++k) {
    const float x = g_reading[0], y = g_reading[1], z = g_reading[2];
    const Eigen::Vector3f h(x, y, z);
    acc.add(h);
  }
  magcal::TwoStepOptions<float> options;
  options.field_strength = 0.5f;
  const auto r = acc.solve(options);
  g_status = static_cast<int>(r.status);
  for (int i = 0; i < 3; ++i) g_result[i] = r.calibration.hard_iron()(i);
  g_result[3] = r.field_strength;
  return 0;
}
