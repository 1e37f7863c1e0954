// Forwarding header, kept for the 0.2 release.
// <magcal/reason.hpp> is now <magcal/core/reason.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/reason.hpp> is deprecated: include <magcal/core/reason.hpp>")
#endif
#include "magcal/core/reason.hpp"
