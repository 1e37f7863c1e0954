// Forwarding header, kept for the 0.2 release.
// <magcal/simulation.hpp> is now <magcal/baseline/simulation.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/simulation.hpp> is deprecated: include <magcal/baseline/simulation.hpp>")
#endif
#include "magcal/baseline/simulation.hpp"
