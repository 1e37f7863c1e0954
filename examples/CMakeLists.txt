# The demo calibration (simulated data).
add_executable(magcal_demo demo.cpp)
target_link_libraries(magcal_demo PRIVATE magcal::magcal magcal_warnings)
# Against the shared explicit instantiations, as the examples below (its source stays a user's).
if(TARGET magcal_instances AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_link_libraries(magcal_demo PRIVATE magcal_instances)
  target_compile_options(magcal_demo PRIVATE -include magcal_instances.hpp)
endif()

# The examples (README, "The library"): small complete programs to copy, each built and run by the
# test suite on the data it simulates (each checks its result against its own truth).
set(_magcal_examples calibrate_csv streaming alignment)
if(TARGET magcal::geomag)
  list(APPEND _magcal_examples true_heading)
endif()
foreach(e ${_magcal_examples})
  add_executable(example_${e} ${e}.cpp)
  target_link_libraries(example_${e} PRIVATE magcal::magcal magcal_warnings)
  # Built here against the shared explicit instantiations (instances/), force-included so the
  # programs' sources stay what a user copies (magcal's headers only); for the build's time.
  if(TARGET magcal_instances AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_link_libraries(example_${e} PRIVATE magcal_instances)
    target_compile_options(example_${e} PRIVATE -include magcal_instances.hpp)
  endif()
  if(e STREQUAL "true_heading")
    target_link_libraries(example_${e} PRIVATE magcal::geomag)
  endif()
  if(MAGCAL_BUILD_TESTS)
    add_test(NAME example_${e} COMMAND example_${e} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  endif()
endforeach()
