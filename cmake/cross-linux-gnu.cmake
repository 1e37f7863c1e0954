# The body of magcal's cross toolchain files (toolchain-<triple>.cmake), which set
# CMAKE_SYSTEM_PROCESSOR, MAGCAL_CROSS_TRIPLE and MAGCAL_CROSS_QEMU and include this file.
# Eigen and Catch2 v2 are header-only and architecture-independent (/usr/include/eigen3,
# /usr/include/catch2, their CMake configs under /usr/share and /usr/lib/cmake), so packages are
# looked up in the host's /usr as well as in the target's root; libraries and headers only in the
# target's. GeographicLib, Google Benchmark and the CLI's libraries are not installed for the
# target: the cross presets switch the apps, the benchmark and magcal::geomag off.
set(CMAKE_SYSTEM_NAME Linux)

set(CMAKE_C_COMPILER ${MAGCAL_CROSS_TRIPLE}-gcc)
set(CMAKE_CXX_COMPILER ${MAGCAL_CROSS_TRIPLE}-g++)

set(CMAKE_FIND_ROOT_PATH /usr/${MAGCAL_CROSS_TRIPLE})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)

# add_test() commands run through qemu with the target's loader and libraries.
set(CMAKE_CROSSCOMPILING_EMULATOR ${MAGCAL_CROSS_QEMU} -L /usr/${MAGCAL_CROSS_TRIPLE})
