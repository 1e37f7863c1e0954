// magcal's shared instantiations, the extras block of instances.inc for float, 2-D: built only
// for the Python module in the build tree (tests/python.cmake), which binds every model in float.
#define MAGCAL_INSTANCES_FLOAT_EXTRAS
#include "magcal_instances.hpp"

#define MAGCAL_INSTANCE template
#define MAGCAL_S float
#define MAGCAL_I_COMMON 0
#define MAGCAL_I_EXTRAS 1
#define MAGCAL_D 2
#include "instances.inc"
