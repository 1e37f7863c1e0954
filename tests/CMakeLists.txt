# magcal's tests: Catch2 v3 when the system has it, else Debian's v2 package.
find_package(Catch2 3 QUIET CONFIG)
if(Catch2_FOUND)
  add_library(magcal_test_main INTERFACE)
  target_link_libraries(magcal_test_main INTERFACE Catch2::Catch2WithMain)
  target_compile_definitions(magcal_test_main INTERFACE MAGCAL_CATCH2_V3)
else()
  find_package(Catch2 2 REQUIRED CONFIG)
  add_library(magcal_test_main STATIC catch_main.cpp)
  target_link_libraries(magcal_test_main PUBLIC Catch2::Catch2)
  # The test framework's own code, not magcal's: -O1 (the last -O wins) builds it in 2/3 of
  # -O3's time (gcc 12: 21 s against 32) and runs the assertions as fast as the tests need.
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(magcal_test_main PRIVATE -O1)
  endif()
  # Nor is it sanitized in the sanitize preset (its instrumented build took longer than most
  # tests'; magcal's code, in the tests and the instances, keeps the sanitizers).
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang" AND CMAKE_CXX_FLAGS MATCHES "-fsanitize=")
    target_compile_options(magcal_test_main PRIVATE -fno-sanitize=all)
  endif()
endif()
target_include_directories(magcal_test_main INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

# The heavy templates, instantiated once for every test (instances/magcal_instances.hpp, included
# by test_support.hpp; the list is instances/instances.inc).
add_library(magcal_test_instances INTERFACE)
target_link_libraries(magcal_test_instances INTERFACE magcal_instances)

# In a sanitized build (the sanitize preset: -fsanitize= in CMAKE_CXX_FLAGS) a test's own
# translation unit compiles at -O0, which ASan and UBSan instrument no less (every access is
# kept): the sanitized test sources build in about half the time, while the code they test, the
# shared instances (instances/), keeps the preset's -O1. The tests that run long at -O0
# (test_broad, test_alignment, test_refine, test_tilt, test_joint) pass SANITIZE_OPTIMISED and
# keep -O1. MAGCAL_SANITIZED_BUILD: the top-level CMakeLists.txt.

# magcal_add_test(<name> SOURCES <files...> [LIBS <targets...>] [ARGS <args...>] [OWN_INSTANCES]
#                 [SANITIZE_OPTIMISED])
# One executable and one CTest test per call.
function(magcal_add_test name)
  cmake_parse_arguments(T "OWN_INSTANCES;SANITIZE_OPTIMISED" "" "SOURCES;LIBS;ARGS" ${ARGN})
  set(T_NAME ${name})
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE magcal::magcal magcal_test_main magcal_warnings ${T_LIBS})
  if(NOT T_OWN_INSTANCES)
    target_link_libraries(${T_NAME} PRIVATE magcal_test_instances)
  endif()
  if(MAGCAL_SANITIZED_BUILD AND NOT T_SANITIZE_OPTIMISED)
    target_compile_options(${T_NAME} PRIVATE -O0)  # after the build type's -O1: the last wins
  endif()
  add_test(NAME ${T_NAME} COMMAND ${T_NAME} ${T_ARGS})
endfunction()

magcal_add_test(test_two_step SOURCES test_two_step.cpp)
magcal_add_test(test_accumulator SOURCES test_accumulator.cpp)
magcal_add_test(test_degenerate SOURCES test_degenerate.cpp)
# Against golden outputs recorded on x86-64 without FMA (to 1e-13 of the scale in double): it skips anywhere else, so
# a cross build for another processor does not build it (it could not fail there). The sanitize
# preset leaves it out too: its paths are test_two_step's and test_accumulator's, sanitized there.
option(MAGCAL_TEST_AXIS_REGRESSION "Build tests/test_axis_regression.cpp (x86-64 only)" ON)
if(MAGCAL_TEST_AXIS_REGRESSION AND
   (NOT CMAKE_CROSSCOMPILING OR CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$"))
  magcal_add_test(test_axis_regression SOURCES test_axis_regression.cpp)
  target_compile_definitions(test_axis_regression PRIVATE MAGCAL_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  # The message it prints where the golden outputs cannot match, which CTest reports as skipped.
  set_tests_properties(test_axis_regression PROPERTIES SKIP_REGULAR_EXPRESSION "axis regression skipped")
endif()
magcal_add_test(test_models SOURCES test_models.cpp)
# Model choice (auto_fit's F tests) and the magnetometer-to-IMU alignment: logic in double over
# the numerics the other tests check; the cross presets leave them to x86-64 for CI's time
# (MAGCAL_TEST_CHOICE_ALIGNMENT=OFF; docs/reliability.md).
option(MAGCAL_TEST_CHOICE_ALIGNMENT "Build tests/test_auto.cpp and tests/test_alignment.cpp" ON)
# Its Monte Carlo cases ([montecarlo]: the choice, sigma and spike statistics over hundreds of
# fits, and the benchmark's trust targets) are statistics of arithmetic the test preset checks;
# sanitized (Eigen at -O1 under ASan) they took 311 of the sanitize preset's 319 s of tests, so
# a sanitized build runs the other cases, which take every path of auto_fit() on a few logs.
if(MAGCAL_TEST_CHOICE_ALIGNMENT)
  if(MAGCAL_SANITIZED_BUILD)
    magcal_add_test(test_auto SOURCES test_auto.cpp ARGS "~[montecarlo]")
  else()
    magcal_add_test(test_auto SOURCES test_auto.cpp)
  endif()
endif()
# No heap in the hot paths: the test counts every allocation through glibc's replaceable
# malloc family (tests/test_no_malloc.cpp), so it builds only against glibc. Heap use of
# fixed-size Eigen code is decided at compile time by the sizes, not the processor: the sanitize
# (whose ASan owns malloc) and cross presets leave it to the Release build
# (MAGCAL_TEST_NO_MALLOC=OFF; docs/reliability.md).
option(MAGCAL_TEST_NO_MALLOC "Build tests/test_no_malloc.cpp (glibc)" ON)
if(MAGCAL_TEST_NO_MALLOC)
  include(CheckCXXSourceCompiles)
  check_cxx_source_compiles("#include <cstdlib>
#ifndef __GLIBC__
#error not glibc
#endif
int main() { return 0; }" MAGCAL_HAVE_GLIBC)
  if(MAGCAL_HAVE_GLIBC)
    magcal_add_test(test_no_malloc SOURCES test_no_malloc.cpp)
  else()
    message(STATUS "magcal: tests/test_no_malloc.cpp needs glibc's replaceable malloc; not built")
  endif()
endif()
# Every header in two translation units: a missing `inline` is a multiple-definition error at
# link time, the same for every target and every flag, so the sanitize and cross presets leave
# it to the test preset (MAGCAL_TEST_HEADERS=OFF).
option(MAGCAL_TEST_HEADERS "Build tests/test_headers_{a,b}.cpp" ON)
if(MAGCAL_TEST_HEADERS)
  magcal_add_test(test_headers SOURCES test_headers_a.cpp test_headers_b.cpp test_headers_moved.cpp)
endif()
# The published tables (docs/results/*.md and the README's generated blocks) equal what
# scripts/results.py renders from the committed benchmark results (docs/results/*.json).
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME test_results_tables
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/results.py check)
else()
  message(STATUS "magcal: no python3, so the published tables are not checked (test_results_tables)")
endif()
# The layout rule (a folder of include/magcal includes only the folders beneath it), checked on
# the source tree by cmake/check_layout.cmake, which prints the include graph by folder.
add_test(NAME test_layout
         COMMAND ${CMAKE_COMMAND} -DMAGCAL_INCLUDE_DIR=${PROJECT_SOURCE_DIR}/include
                 -P ${PROJECT_SOURCE_DIR}/cmake/check_layout.cmake)
# The heading and the refinement: the armhf cross preset leaves them to x86-64 and aarch64 for
# CI's time (MAGCAL_TEST_HEADING=OFF, MAGCAL_TEST_REFINE=OFF; docs/reliability.md, section 5).
# Under an emulator (the cross presets) the refinement's Monte Carlo case ([montecarlo], 300
# noisy fits per model: statistics of the arithmetic the other cases run there) is left out.
option(MAGCAL_TEST_HEADING "Build tests/test_heading.cpp" ON)
option(MAGCAL_TEST_REFINE "Build tests/test_refine.cpp" ON)
if(MAGCAL_TEST_HEADING)
  magcal_add_test(test_heading SOURCES test_heading.cpp)
endif()
if(MAGCAL_TEST_REFINE)
  set(_magcal_refine_args "")
  if(CMAKE_CROSSCOMPILING_EMULATOR)
    set(_magcal_refine_args "~[montecarlo]")
  endif()
  magcal_add_test(test_refine SOURCES test_refine.cpp SANITIZE_OPTIMISED ARGS ${_magcal_refine_args})
  unset(_magcal_refine_args)
endif()
# The one Levenberg-Marquardt solver (detail/lm.hpp) on small problems of known minimum.
magcal_add_test(test_lm SOURCES test_lm.cpp OWN_INSTANCES)
magcal_add_test(test_segments SOURCES test_segments.cpp)
# The autopilots' standard rotations against their published test values.
magcal_add_test(test_rotations SOURCES test_rotations.cpp OWN_INSTANCES)
# The vector fit, the mounting rotation and the interference report on simulated flights (at -O0
# its sanitized run took 73 s: SANITIZE_OPTIMISED keeps -O1). The cross presets leave it to
# x86-64 (MAGCAL_TEST_VECTOR=OFF: double least squares on the numerics the core tests check on
# the targets; CI's time, docs/reliability.md).
option(MAGCAL_TEST_VECTOR "Build tests/test_vector.cpp" ON)
if(MAGCAL_TEST_VECTOR)
  magcal_add_test(test_vector SOURCES test_vector.cpp OWN_INSTANCES SANITIZE_OPTIMISED)
endif()
if(MAGCAL_TEST_CHOICE_ALIGNMENT)
  magcal_add_test(test_alignment SOURCES test_alignment.cpp SANITIZE_OPTIMISED)
  magcal_add_test(test_tilt SOURCES test_tilt.cpp SANITIZE_OPTIMISED)
  magcal_add_test(test_joint SOURCES test_joint.cpp SANITIZE_OPTIMISED)
endif()

# The core headers compile with exceptions and RTTI off (embedded profile). A compile-only check
# (nothing runs it or links it), and what it checks is the compiler's front end (a throw, a
# try or a typeid is an error under these flags at any optimisation level), so it is compiled
# without optimisation: the same instantiations are optimised, with -Werror, in instances/.
# CI builds it once, in the sanitize preset (clang, -Werror), whose front end takes a quarter of
# gcc's time on this code; the test and cross presets leave it out
# (MAGCAL_BUILD_COMPILE_CHECKS=OFF). A plain build
# has it on.
if(MAGCAL_BUILD_COMPILE_CHECKS)
  add_library(magcal_noexcept_check OBJECT noexcept_check.cpp)
  target_link_libraries(magcal_noexcept_check PRIVATE magcal::magcal magcal_warnings)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(magcal_noexcept_check PRIVATE -fno-exceptions -fno-rtti -O0)
  endif()
  # Each header alone, twice (it includes what it uses, and its guard holds), in a translation
  # unit of its own; compile-only, unoptimised, like the check above. The forwarding headers of
  # the old flat paths are left to test_headers_moved (each includes one checked header).
  # Neither check is run, so neither is instrumented in a sanitized build (CI's time).
  file(GLOB_RECURSE _magcal_headers RELATIVE "${PROJECT_SOURCE_DIR}/include" CONFIGURE_DEPENDS
       "${PROJECT_SOURCE_DIR}/include/magcal/*.hpp")
  set(_magcal_alone_sources "")
  foreach(_h IN LISTS _magcal_headers)
    if(_h MATCHES "^magcal/geomag" AND NOT TARGET magcal::geomag)
      continue()
    endif()
    file(STRINGS "${PROJECT_SOURCE_DIR}/include/${_h}" _first LIMIT_COUNT 1)
    if(_first MATCHES "^// Forwarding header")
      continue()
    endif()
    string(MAKE_C_IDENTIFIER "${_h}" _id)
    set(_src "${CMAKE_CURRENT_BINARY_DIR}/header_alone/${_id}.cpp")
    set(_text "#include <${_h}>\n#include <${_h}>\n")
    if(EXISTS "${_src}")
      file(READ "${_src}" _old)
    else()
      set(_old "")
    endif()
    if(NOT _old STREQUAL _text)
      file(WRITE "${_src}" "${_text}")
    endif()
    list(APPEND _magcal_alone_sources "${_src}")
  endforeach()
  add_library(magcal_header_alone_check OBJECT ${_magcal_alone_sources})
  target_link_libraries(magcal_header_alone_check PRIVATE magcal::magcal magcal_warnings)
  if(TARGET magcal::geomag)
    target_link_libraries(magcal_header_alone_check PRIVATE magcal::geomag)
  endif()
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(magcal_header_alone_check PRIVATE -O0)
  endif()
  if(MAGCAL_SANITIZED_BUILD)
    target_compile_options(magcal_header_alone_check PRIVATE -fno-sanitize=all)
    target_compile_options(magcal_noexcept_check PRIVATE -fno-sanitize=all)
  endif()
  unset(_magcal_headers)
  unset(_magcal_alone_sources)
endif()

include(${CMAKE_CURRENT_SOURCE_DIR}/cli.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/package.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/estimation.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/geomag.cmake OPTIONAL)  # checks its own targets
include(${CMAKE_CURRENT_SOURCE_DIR}/reliability.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/python.cmake)
