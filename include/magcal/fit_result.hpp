// Forwarding header, kept for the 0.2 release.
// <magcal/fit_result.hpp> is now <magcal/fit/fit_result.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/fit_result.hpp> is deprecated: include <magcal/fit/fit_result.hpp>")
#endif
#include "magcal/fit/fit_result.hpp"
