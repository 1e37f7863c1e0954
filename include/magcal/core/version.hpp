// magcal: the library's version (semantic versioning; CMake's project(magcal VERSION ...)).
#pragma once

#define MAGCAL_VERSION_MAJOR 0
#define MAGCAL_VERSION_MINOR 1
#define MAGCAL_VERSION_PATCH 0
/// MAJOR * 10000 + MINOR * 100 + PATCH, for #if comparisons.
#define MAGCAL_VERSION (MAGCAL_VERSION_MAJOR * 10000 + MAGCAL_VERSION_MINOR * 100 + MAGCAL_VERSION_PATCH)
#define MAGCAL_VERSION_STRING "0.1.0"
