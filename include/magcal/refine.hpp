// Forwarding header, kept for the 0.2 release.
// <magcal/refine.hpp> is now <magcal/fit/refine.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/refine.hpp> is deprecated: include <magcal/fit/refine.hpp>")
#endif
#include "magcal/fit/refine.hpp"
