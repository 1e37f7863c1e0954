// Forwarding header, kept for the 0.2 release.
// <magcal/swing.hpp> is now <magcal/attitude/swing.hpp>;
// define MAGCAL_WARN_MOVED_HEADERS to be told where each old path went.
#pragma once
#if defined(MAGCAL_WARN_MOVED_HEADERS)
#pragma message("<magcal/swing.hpp> is deprecated: include <magcal/attitude/swing.hpp>")
#endif
#include "magcal/attitude/swing.hpp"
