// Forwarding header, kept for the 0.2 release.
// <magcal/joint.hpp> is now <magcal/attitude/joint.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/joint.hpp> is deprecated: include <magcal/attitude/joint.hpp>")
#endif
#include "magcal/attitude/joint.hpp"
