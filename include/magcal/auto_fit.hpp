// Forwarding header, kept for the 0.2 release.
// <magcal/auto_fit.hpp> is now <magcal/fit/auto_fit.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/auto_fit.hpp> is deprecated: include <magcal/fit/auto_fit.hpp>")
#endif
#include "magcal/fit/auto_fit.hpp"
