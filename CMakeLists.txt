cmake_minimum_required(VERSION 3.21)
project(magcal VERSION 0.1.0 DESCRIPTION "Strapdown magnetometer calibration without a heading reference"
        LANGUAGES CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

option(MAGCAL_BUILD_TESTS "Build magcal's tests" ${PROJECT_IS_TOP_LEVEL})
option(MAGCAL_BUILD_APPS "Build the magcal command-line tool" ${PROJECT_IS_TOP_LEVEL})
option(MAGCAL_BUILD_BENCH "Build the benchmark and the demo" ${PROJECT_IS_TOP_LEVEL})
option(MAGCAL_INSTALL "Generate install rules" ${PROJECT_IS_TOP_LEVEL})
option(MAGCAL_BUILD_COMPILE_CHECKS
       "Build the compile-only check of the core without exceptions and RTTI (tests/noexcept_check.cpp)" ON)
option(MAGCAL_BUILD_PYTHON "Build the Python module in the build tree and test it (tests/python.cmake)"
       ${PROJECT_IS_TOP_LEVEL})
option(MAGCAL_WERROR "Treat warnings as errors in magcal's own targets" OFF)

# Eigen: looked up unversioned (Eigen 5 refuses a "3.4" request), then checked here.
find_package(Eigen3 REQUIRED NO_MODULE)
if(DEFINED Eigen3_VERSION AND Eigen3_VERSION VERSION_LESS 3.4)
  message(FATAL_ERROR "magcal needs Eigen 3.4 or newer, found ${Eigen3_VERSION}")
endif()

# include/magcal/core/version.hpp carries the same version as project().
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/include/magcal/core/version.hpp" _magcal_version_line
     REGEX "^#define MAGCAL_VERSION_STRING ")
if(NOT _magcal_version_line MATCHES "\"${PROJECT_VERSION}\"")
  message(FATAL_ERROR "include/magcal/core/version.hpp (${_magcal_version_line}) and project(VERSION ${PROJECT_VERSION}) differ")
endif()
unset(_magcal_version_line)

# The core: header-only, Eigen only.
add_library(magcal INTERFACE)
add_library(magcal::magcal ALIAS magcal)
target_include_directories(magcal INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(magcal INTERFACE Eigen3::Eigen)
target_compile_features(magcal INTERFACE cxx_std_17)
# std::thread in the refinement's sums (RefineOptions::threads, fit/refine.hpp): the platform's
# thread library where it has one (glibc 2.34 and later need none, older ones -pthread).
find_package(Threads)
if(Threads_FOUND)
  target_link_libraries(magcal INTERFACE Threads::Threads)
endif()

# Warnings for magcal's own binaries only (never exported to consumers).
add_library(magcal_warnings INTERFACE)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(magcal_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                                   -Wno-sign-conversion)
  if(MAGCAL_WERROR)
    target_compile_options(magcal_warnings INTERFACE -Werror)
  endif()
endif()

# Optional parts with their own dependencies.
include(cmake/MagcalGeomag.cmake OPTIONAL)

# A sanitized build (the sanitize preset: -fsanitize= in CMAKE_CXX_FLAGS): the tests' and the
# CLI commands' own translation units compile at -O0 there (tests/CMakeLists.txt, apps/).
set(MAGCAL_SANITIZED_BUILD OFF)
if(CMAKE_CXX_FLAGS MATCHES "-fsanitize=" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(MAGCAL_SANITIZED_BUILD ON)
endif()

# The heavy templates compiled once for the tests, the CLI and the benchmark
# (instances/magcal_instances.hpp).
if(MAGCAL_BUILD_TESTS OR MAGCAL_BUILD_APPS OR MAGCAL_BUILD_BENCH)
  add_subdirectory(instances)
endif()

if(MAGCAL_BUILD_APPS)
  add_subdirectory(apps)
endif()
# Before examples/, which adds a test per example.
if(MAGCAL_BUILD_TESTS)
  enable_testing()
endif()
if(MAGCAL_BUILD_BENCH)
  add_subdirectory(examples)
  add_subdirectory(bench)
endif()

# The main job: the demo calibration, `magcal fit` on the demo's log, and the benchmark.
if(TARGET magcal_demo AND TARGET magcal_bench AND TARGET magcal_cli)
  add_custom_target(run-demo
    COMMAND magcal_demo --log ${CMAKE_CURRENT_BINARY_DIR}/demo_log.csv
    COMMAND ${CMAKE_COMMAND} -E echo "== magcal fit --field 0.5 demo_log.csv"
    COMMAND magcal_cli fit --field 0.5 ${CMAKE_CURRENT_BINARY_DIR}/demo_log.csv
    COMMAND magcal_bench --out ${CMAKE_CURRENT_BINARY_DIR}/bench-results
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    USES_TERMINAL VERBATIM)
endif()
if(MAGCAL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(MAGCAL_INSTALL)
  install(TARGETS magcal EXPORT magcalTargets)
  install(DIRECTORY include/magcal DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  set(MAGCAL_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/magcal)
  install(EXPORT magcalTargets NAMESPACE magcal:: DESTINATION ${MAGCAL_CMAKE_DIR})
  configure_package_config_file(cmake/magcalConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/magcalConfig.cmake INSTALL_DESTINATION ${MAGCAL_CMAKE_DIR})
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/magcalConfigVersion.cmake
    COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/magcalConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/magcalConfigVersion.cmake
          DESTINATION ${MAGCAL_CMAKE_DIR})
endif()
