// Forwarding header, kept for the 0.2 release.
// <magcal/status.hpp> is now <magcal/core/status.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/status.hpp> is deprecated: include <magcal/core/status.hpp>")
#endif
#include "magcal/core/status.hpp"
