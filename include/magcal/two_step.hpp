// Forwarding header, kept for the 0.2 release.
// <magcal/two_step.hpp> is now <magcal/fit/two_step.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/two_step.hpp> is deprecated: include <magcal/fit/two_step.hpp>")
#endif
#include "magcal/fit/two_step.hpp"
