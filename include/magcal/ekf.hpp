// Forwarding header, kept for the 0.2 release.
// <magcal/ekf.hpp> is now <magcal/baseline/ekf.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/ekf.hpp> is deprecated: include <magcal/baseline/ekf.hpp>")
#endif
#include "magcal/baseline/ekf.hpp"
