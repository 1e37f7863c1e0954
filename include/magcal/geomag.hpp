// Forwarding header, kept for the 0.2 release.
// <magcal/geomag.hpp> is now <magcal/geomag/geomag.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/geomag.hpp> is deprecated: include <magcal/geomag/geomag.hpp>")
#endif
#include "magcal/geomag/geomag.hpp"
