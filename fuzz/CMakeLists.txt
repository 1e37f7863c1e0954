# magcal's libFuzzer targets (issue 5). A project of its own, configured with clang:
#
#   cmake -S fuzz -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++
#   cmake --build build/fuzz
#   build/fuzz/fuzz_two_step -max_total_time=30 build/fuzz/work/fuzz_two_step fuzz/corpus/fuzz_two_step
#
# scripts/ci-reliability.sh does exactly this for every target; scripts/fuzz-long.sh runs each
# for a million inputs (outside CI). Each target is built with libFuzzer, AddressSanitizer and
# UndefinedBehaviorSanitizer (libclang-rt-14-dev on Debian 12).
cmake_minimum_required(VERSION 3.21)
project(magcal_fuzz LANGUAGES CXX)

if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "magcal fuzz targets need clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

find_package(Eigen3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED CONFIG)
set(MAGCAL_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/..")

add_library(magcal_fuzz_flags INTERFACE)
target_compile_features(magcal_fuzz_flags INTERFACE cxx_std_17)
target_compile_options(magcal_fuzz_flags INTERFACE -fsanitize=fuzzer,address,undefined
                       -fno-sanitize-recover=all -fno-omit-frame-pointer -Wall -Wextra)
target_link_options(magcal_fuzz_flags INTERFACE -fsanitize=fuzzer,address,undefined)
target_include_directories(magcal_fuzz_flags INTERFACE "${MAGCAL_ROOT}/include")
target_link_libraries(magcal_fuzz_flags INTERFACE Eigen3::Eigen)

set(MAGCAL_FUZZ_TARGETS fuzz_csv fuzz_calibration fuzz_two_step fuzz_accumulator fuzz_ekf fuzz_ulog
                        fuzz_dataflash)
add_executable(fuzz_csv fuzz_csv.cpp "${MAGCAL_ROOT}/apps/csv.cpp")
target_include_directories(fuzz_csv PRIVATE "${MAGCAL_ROOT}/apps" "${MAGCAL_ROOT}/tests")
# The calibration-file reader (calibration_file.cpp; its log helpers need csv.cpp and, since
# apply and heading read flight logs, the log input and readers to link).
add_executable(fuzz_calibration fuzz_calibration.cpp "${MAGCAL_ROOT}/apps/calibration_file.cpp"
                                "${MAGCAL_ROOT}/apps/csv.cpp" "${MAGCAL_ROOT}/apps/log_input.cpp"
                                "${MAGCAL_ROOT}/apps/log_format.cpp" "${MAGCAL_ROOT}/apps/log_ulog.cpp"
                                "${MAGCAL_ROOT}/apps/log_dataflash.cpp")
target_include_directories(fuzz_calibration PRIVATE "${MAGCAL_ROOT}/apps")
target_link_libraries(fuzz_calibration PRIVATE nlohmann_json::nlohmann_json)
# The native log readers (apps/log_*.cpp); seeds: tests/log_writer.hpp's synthetic logs of 30
# readings, damaged and cut copies, and the text DataFlash excerpt of tests/test_cli_csv.cpp.
add_executable(fuzz_ulog fuzz_ulog.cpp "${MAGCAL_ROOT}/apps/log_ulog.cpp")
add_executable(fuzz_dataflash fuzz_dataflash.cpp "${MAGCAL_ROOT}/apps/log_dataflash.cpp")
foreach(t fuzz_ulog fuzz_dataflash)
  target_include_directories(${t} PRIVATE "${MAGCAL_ROOT}/apps")
endforeach()
add_executable(fuzz_two_step fuzz_two_step.cpp)
add_executable(fuzz_accumulator fuzz_accumulator.cpp)
add_executable(fuzz_ekf fuzz_ekf.cpp)
foreach(t IN LISTS MAGCAL_FUZZ_TARGETS)
  target_link_libraries(${t} PRIVATE magcal_fuzz_flags)
endforeach()
