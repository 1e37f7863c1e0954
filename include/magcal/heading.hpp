// Forwarding header, kept for the 0.2 release.
// <magcal/heading.hpp> is now <magcal/attitude/heading.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/heading.hpp> is deprecated: include <magcal/attitude/heading.hpp>")
#endif
#include "magcal/attitude/heading.hpp"
