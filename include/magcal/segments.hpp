// Forwarding header, kept for the 0.2 release.
// <magcal/segments.hpp> is now <magcal/fit/segments.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/segments.hpp> is deprecated: include <magcal/fit/segments.hpp>")
#endif
#include "magcal/fit/segments.hpp"
