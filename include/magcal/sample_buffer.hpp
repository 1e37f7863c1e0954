// Forwarding header, kept for the 0.2 release.
// <magcal/sample_buffer.hpp> is now <magcal/fit/sample_buffer.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/sample_buffer.hpp> is deprecated: include <magcal/fit/sample_buffer.hpp>")
#endif
#include "magcal/fit/sample_buffer.hpp"
