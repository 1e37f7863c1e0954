// Forwarding header, kept for the 0.2 release.
// <magcal/diagnostics.hpp> is now <magcal/fit/diagnostics.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/diagnostics.hpp> is deprecated: include <magcal/fit/diagnostics.hpp>")
#endif
#include "magcal/fit/diagnostics.hpp"
