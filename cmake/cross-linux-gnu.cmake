# The body of magcal's cross toolchain files (toolchain-<triple>.cmake), which set
# CMAKE_SYSTEM_PROCESSOR, MAGCAL_CROSS_TRIPLE and MAGCAL_CROSS_QEMU and include this file.
# Eigen and Catch2 v2 are header-only and architecture-independent (/usr/include/eigen3,
# /usr/include/catch2, their CMake configs under /usr/share and /usr/lib/cmake), so packages are
# looked up in the host's /usr as well as in the target's root; libraries and headers only in the
# target's. GeographicLib, Google Benchmark and the CLI's libraries are not installed for the
# target: the cross presets switch the apps, the benchmark and magcal::geomag off.
set(CMAKE_SYSTEM_NAME Linux)

# The compiler: the triple's g++ (Debian's g++-<triple>), or with -DMAGCAL_CROSS_CLANG=ON (the
# cross presets) clang++ --target=<triple> on the same target headers, libraries and linker,
# about 3x quicker to build the tests (CI's time).
# clang contracts a*b+c into a fused multiply-add only within one expression by default, g++ also
# across statements (-ffp-contract=fast): the cross builds ask clang for g++'s, the stricter test
# of rounding that depends on FMA.
if(MAGCAL_CROSS_CLANG)
  set(CMAKE_C_COMPILER clang)
  set(CMAKE_CXX_COMPILER clang++)
  set(CMAKE_C_COMPILER_TARGET ${MAGCAL_CROSS_TRIPLE})
  set(CMAKE_CXX_COMPILER_TARGET ${MAGCAL_CROSS_TRIPLE})
  set(CMAKE_C_FLAGS_INIT "-ffp-contract=fast ${MAGCAL_CROSS_CLANG_FLAGS}")
  set(CMAKE_CXX_FLAGS_INIT "-ffp-contract=fast ${MAGCAL_CROSS_CLANG_FLAGS}")
else()
  set(CMAKE_C_COMPILER ${MAGCAL_CROSS_TRIPLE}-gcc)
  set(CMAKE_CXX_COMPILER ${MAGCAL_CROSS_TRIPLE}-g++)
endif()

set(CMAKE_FIND_ROOT_PATH /usr/${MAGCAL_CROSS_TRIPLE})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)

# add_test() commands run through qemu with the target's loader and libraries.
set(CMAKE_CROSSCOMPILING_EMULATOR ${MAGCAL_CROSS_QEMU} -L /usr/${MAGCAL_CROSS_TRIPLE})
