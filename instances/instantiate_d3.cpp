// magcal's shared instantiations (instances.inc) for double, 3-D.
#include "magcal_instances.hpp"

#define MAGCAL_INSTANCE template
#define MAGCAL_S double
#define MAGCAL_I_COMMON 1
#define MAGCAL_I_EXTRAS 1
#define MAGCAL_I_JOINT 1
#define MAGCAL_D 3
#include "instances.inc"
