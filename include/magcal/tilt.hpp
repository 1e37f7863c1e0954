// Forwarding header, kept for the 0.2 release.
// <magcal/tilt.hpp> is now <magcal/attitude/tilt.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/tilt.hpp> is deprecated: include <magcal/attitude/tilt.hpp>")
#endif
#include "magcal/attitude/tilt.hpp"
