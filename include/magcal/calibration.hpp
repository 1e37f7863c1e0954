// Forwarding header, kept for the 0.2 release.
// <magcal/calibration.hpp> is now <magcal/core/calibration.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/calibration.hpp> is deprecated: include <magcal/core/calibration.hpp>")
#endif
#include "magcal/core/calibration.hpp"
