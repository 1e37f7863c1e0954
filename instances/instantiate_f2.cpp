// magcal's shared instantiations (instances.inc) for float, 2-D.
#include "magcal_instances.hpp"

#define MAGCAL_INSTANCE template
#define MAGCAL_S float
#define MAGCAL_I_COMMON 1
#define MAGCAL_I_EXTRAS 0
#define MAGCAL_D 2
#include "instances.inc"
