// Forwarding header, kept for the 0.2 release.
// <magcal/refine_summary.hpp> is now <magcal/core/refine_summary.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/refine_summary.hpp> is deprecated: include <magcal/core/refine_summary.hpp>")
#endif
#include "magcal/core/refine_summary.hpp"
