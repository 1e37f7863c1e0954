// Explicit instantiation declarations of the heavy magcal templates, for the float and double,
// 2-D and 3-D combinations (the list: instances.inc). Eigen's fixed-size algebra takes seconds to
// compile per instantiation; a translation unit that includes this header uses the copies
// compiled once in the magcal_instances library (link magcal_instances, or
// magcal_instances_double for double only) instead of compiling its own. Build-internal: neither
// installed nor exported, and no change to the headers' behaviour (the same code, compiled in
// another translation unit with the same flags).
//
// The float extras (instances.inc) are declared only where MAGCAL_INSTANCES_FLOAT_EXTRAS is
// defined, by a target that links magcal_instances_float_extras (the Python module's).
//
// Do not include it in a translation unit that changes how Eigen or magcal compile (e.g.
// EIGEN_RUNTIME_NO_MALLOC, a custom eigen_assert): that one must instantiate its own copies.
#pragma once

#include <magcal/baseline/ekf.hpp>
#include <magcal/magcal.hpp>

#define MAGCAL_INSTANCE extern template
#define MAGCAL_S float
#define MAGCAL_I_COMMON 1
#ifdef MAGCAL_INSTANCES_FLOAT_EXTRAS
#define MAGCAL_I_EXTRAS 1
#else
#define MAGCAL_I_EXTRAS 0
#endif
#define MAGCAL_D 2
#include "instances.inc"
#undef MAGCAL_D
#define MAGCAL_D 3
#include "instances.inc"
#undef MAGCAL_D
#undef MAGCAL_I_EXTRAS
#undef MAGCAL_S
#define MAGCAL_S double
#define MAGCAL_I_EXTRAS 1
#define MAGCAL_I_JOINT 1
#define MAGCAL_D 2
#include "instances.inc"
#undef MAGCAL_D
#define MAGCAL_D 3
#include "instances.inc"
#undef MAGCAL_D
#undef MAGCAL_I_EXTRAS
#undef MAGCAL_I_JOINT
#undef MAGCAL_I_COMMON
#undef MAGCAL_S
#undef MAGCAL_INSTANCE
