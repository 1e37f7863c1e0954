// Forwarding header, kept for the 0.2 release.
// <magcal/options.hpp> is now <magcal/core/options.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/options.hpp> is deprecated: include <magcal/core/options.hpp>")
#endif
#include "magcal/core/options.hpp"
