// Forwarding header, kept for the 0.2 release.
// <magcal/constants.hpp> is now <magcal/core/constants.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/constants.hpp> is deprecated: include <magcal/core/constants.hpp>")
#endif
#include "magcal/core/constants.hpp"
