// Forwarding header, kept for the 0.2 release.
// <magcal/crlb.hpp> is now <magcal/fit/crlb.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/crlb.hpp> is deprecated: include <magcal/fit/crlb.hpp>")
#endif
#include "magcal/fit/crlb.hpp"
