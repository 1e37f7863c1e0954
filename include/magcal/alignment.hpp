// Forwarding header, kept for the 0.2 release.
// <magcal/alignment.hpp> is now <magcal/attitude/alignment.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/alignment.hpp> is deprecated: include <magcal/attitude/alignment.hpp>")
#endif
#include "magcal/attitude/alignment.hpp"
