# The heavy templates instantiated once (magcal_instances.hpp, instances.inc), for the tests and
# the CLI: one translation unit per scalar and dimension, so that they compile in parallel with
# their users. Build-internal, never installed or exported.
add_library(magcal_instances_float STATIC instantiate_f2.cpp instantiate_f3.cpp)
add_library(magcal_instances_double STATIC instantiate_d2.cpp instantiate_d3.cpp)
# The float extras (auto_fit, model_fit, diagnose, alignment): only the Python
# module in the build tree links them (tests/python.cmake), so they build only then.
add_library(magcal_instances_float_extras STATIC EXCLUDE_FROM_ALL
            instantiate_f2_extras.cpp instantiate_f3_extras.cpp)
target_compile_definitions(magcal_instances_float_extras INTERFACE MAGCAL_INSTANCES_FLOAT_EXTRAS)
foreach(t magcal_instances_float magcal_instances_double magcal_instances_float_extras)
  target_include_directories(${t} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${t} PUBLIC magcal::magcal PRIVATE magcal_warnings)
endforeach()
add_library(magcal_instances INTERFACE)
target_link_libraries(magcal_instances INTERFACE magcal_instances_float magcal_instances_double)
