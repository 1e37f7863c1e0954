// Forwarding header, kept for the 0.2 release.
// <magcal/assert.hpp> is now <magcal/core/assert.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/assert.hpp> is deprecated: include <magcal/core/assert.hpp>")
#endif
#include "magcal/core/assert.hpp"
