# Cross toolchain: Debian's arm-linux-gnueabihf g++ (package g++-arm-linux-gnueabihf), tests run under qemu-user (qemu-arm).
#   cmake --preset cross-armhf    (or -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-arm-linux-gnueabihf.cmake)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(MAGCAL_CROSS_TRIPLE arm-linux-gnueabihf)
set(MAGCAL_CROSS_QEMU qemu-arm)
include(${CMAKE_CURRENT_LIST_DIR}/cross-linux-gnu.cmake)
