# Cross toolchain: Debian's aarch64-linux-gnu g++ (package g++-aarch64-linux-gnu), tests run under qemu-user (qemu-aarch64).
#   cmake --preset cross-aarch64  (or -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64-linux-gnu.cmake)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(MAGCAL_CROSS_TRIPLE aarch64-linux-gnu)
set(MAGCAL_CROSS_QEMU qemu-aarch64)
include(${CMAKE_CURRENT_LIST_DIR}/cross-linux-gnu.cmake)
