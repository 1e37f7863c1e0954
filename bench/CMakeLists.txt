# magcal_bench: accuracy against the Cramer-Rao bound, the paper's claims, and speed.
# Needs Google Benchmark (libbenchmark-dev), CLI11 and nlohmann_json; skipped with a message if
# any is missing. Never exported, never installed; built with the project's own flags (no -march).
find_package(benchmark QUIET)
find_package(CLI11 QUIET)
find_package(nlohmann_json QUIET)
if(NOT benchmark_FOUND OR NOT CLI11_FOUND OR NOT nlohmann_json_FOUND)
  message(STATUS "magcal: benchmark skipped (needs Google Benchmark, CLI11 and nlohmann_json)")
  return()
endif()

# The speed study (speed.cpp, the largest translation unit of the benchmark) can be left out:
# the test preset does, for CI's time (its smoke run then checks the accuracy studies only);
# the demo preset, the README's main command, builds and runs it.
option(MAGCAL_BENCH_SPEED "Build the benchmark's speed study (bench/speed.cpp)" ON)
add_executable(magcal_bench main.cpp accuracy.cpp models.cpp refine.cpp vector.cpp)
if(MAGCAL_BENCH_SPEED)
  target_sources(magcal_bench PRIVATE speed.cpp)
  # The CLI's CSV reader against the bytes' floor and the reader it replaced, and the CLI's whole
  # fit on the same log (bench/csv_speed.cpp).
  if(TARGET magcal_cli_core)
    target_sources(magcal_bench PRIVATE csv_speed.cpp)
    target_link_libraries(magcal_bench PRIVATE magcal_cli_core)
    target_include_directories(magcal_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)  # csv_reference.hpp
    target_compile_definitions(magcal_bench PRIVATE MAGCAL_BENCH_CSV)
    if(TARGET magcal_cli)
      target_compile_definitions(magcal_bench PRIVATE MAGCAL_BENCH_CLI_PATH="$<TARGET_FILE:magcal_cli>")
      add_dependencies(magcal_bench magcal_cli)
    endif()
  endif()
else()
  target_compile_definitions(magcal_bench PRIVATE MAGCAL_BENCH_NO_SPEED)
endif()
# magcal_instances_double: models.cpp's auto_fit and crlb come from instances/ (the same code and
# flags, compiled once for the tests, the CLI and the benchmark); speed.cpp compiles its own.
target_link_libraries(magcal_bench PRIVATE magcal::magcal magcal_instances_double magcal_warnings
                                           benchmark::benchmark CLI11::CLI11 nlohmann_json::nlohmann_json)
# The swing baseline (bench/swing.cpp) needs the field model at two places.
if(TARGET magcal::geomag)
  target_sources(magcal_bench PRIVATE swing.cpp)
  target_link_libraries(magcal_bench PRIVATE magcal::geomag)
  target_compile_definitions(magcal_bench PRIVATE MAGCAL_BENCH_SWING)
endif()
string(TOUPPER "${CMAKE_BUILD_TYPE}" _magcal_bt)
target_compile_definitions(magcal_bench PRIVATE
  MAGCAL_BENCH_CXX_FLAGS="${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_magcal_bt}}"
  MAGCAL_BENCH_BUILD_TYPE="${CMAKE_BUILD_TYPE}"
  MAGCAL_BENCH_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
if(NOT CMAKE_BUILD_TYPE STREQUAL "Release" AND NOT CMAKE_BUILD_TYPE STREQUAL "RelWithDebInfo")
  message(STATUS "magcal: magcal_bench built as '${CMAKE_BUILD_TYPE}'; its timings mean little outside Release")
endif()

# The smoke run is registered in tests/estimation.cmake (tests are enabled after bench/ is added).

# The speed study alone, built with -march=native (this machine's SIMD), to set beside
# magcal_bench's table (no -march). Off by default; never installed.
option(MAGCAL_BENCH_NATIVE "Also build magcal_bench_native: the speed study with -march=native" OFF)
if(MAGCAL_BENCH_NATIVE)
  add_executable(magcal_bench_native main.cpp speed.cpp)
  target_link_libraries(magcal_bench_native PRIVATE magcal::magcal magcal_warnings benchmark::benchmark
                                                    CLI11::CLI11 nlohmann_json::nlohmann_json)
  target_compile_options(magcal_bench_native PRIVATE -march=native)
  target_compile_definitions(magcal_bench_native PRIVATE MAGCAL_BENCH_SPEED_ONLY
    MAGCAL_BENCH_MARCH="-march=native"
    MAGCAL_BENCH_CXX_FLAGS="${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_magcal_bt}} -march=native"
    MAGCAL_BENCH_BUILD_TYPE="${CMAKE_BUILD_TYPE}"
    MAGCAL_BENCH_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
endif()
