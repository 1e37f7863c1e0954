#!/bin/sh
# The float streaming path of every model, built for a bare-metal Cortex-M4F (issue 11, part 4):
# compile and link only (no emulator), -Os -fno-exceptions -fno-rtti, --gc-sections,
# newlib-nano. Fails if a printf-family function, a double-precision helper (__aeabi_d*,
# __aeabi_f2d, __aeabi_[u]i2d, __aeabi_[u]l2d) or the heap (malloc, free, calloc, realloc,
# _sbrk) is linked, or if the axis image is not under 12,000 B; the C++ runtime (operator
# new/delete, __cxa_*, the personality routine) is not linked at all (no libstdc++/libsupc++:
# a reference to it fails the link). Prints flash (text + data) and RAM (data + bss) per model.
#
# The core is header-only, so the image is linked by the C driver, without libstdc++'s library:
# it needs Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi and libstdc++-arm-none-eabi-dev
# (the C++ headers, 1 MB; not libstdc++-arm-none-eabi-newlib, 313 MB), which
# `scripts/install-deps.sh --ci` installs; scripts/ci-reliability.sh runs this as its step
# "baremetal".
# Usage: scripts/baremetal.sh [build-dir]   (default build/baremetal)
set -eu
src=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-"$src/build/baremetal"}
mkdir -p "$out"
eigen=${EIGEN_INCLUDE:-/usr/include/eigen3}
cxx=${CXX_ARM:-arm-none-eabi-g++}
cc=${CC_ARM:-arm-none-eabi-gcc}
target="-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard"
flags="$target -Os -std=c++17
  -fno-exceptions -fno-rtti -ffunction-sections -fdata-sections -DNDEBUG -DEIGEN_NO_DEBUG"
status=0
axis_flash=0
printf '%-8s %10s %10s %10s %10s\n' model text data bss "flash/RAM"
for model in Axis Full Sphere; do
  elf="$out/magcal_$model.elf"
  # shellcheck disable=SC2086
  "$cxx" $flags -I"$src/include" -isystem "$eigen" -DMAGCAL_BAREMETAL_MODEL="$model" \
    -c "$src/tools/baremetal.cpp" -o "$out/magcal_$model.o"
  # shellcheck disable=SC2086
  "$cc" $target "$out/magcal_$model.o" -o "$elf" --specs=nano.specs --specs=nosys.specs \
    -Wl,--gc-sections -Wl,-Map="$out/magcal_$model.map" -lm
  set -- $(arm-none-eabi-size "$elf" | awk 'NR == 2 { print $1, $2, $3 }')
  printf '%-8s %10s %10s %10s %6s B / %s B\n' "$model" "$1" "$2" "$3" $(($1 + $2)) $(($2 + $3))
  if [ "$model" = Axis ]; then axis_flash=$(($1 + $2)); fi
  bad=$(arm-none-eabi-nm "$elf" | awk '{ print $NF }' |
        grep -E '^(_?_?(v?s?n?f?printf|_vfprintf_r|_svfprintf_r|_vfiprintf_r|_printf_i)|__aeabi_d[a-z0-9]+|__aeabi_f2d|__aeabi_u?[il]2d|_?_?(malloc|free|calloc|realloc)(_r)?|_sbrk(_r)?)$' || true)
  if [ -n "$bad" ]; then
    echo "  $model links:" $bad
    status=1
  fi
done
# Issue 11's target: the axis model's image under 12 kB of flash, read as 12,000 B (the stricter
# reading; 12 KiB would be 12,288).
if [ "$axis_flash" -lt 12000 ]; then verdict=PASS; else verdict=MISS; status=1; fi
echo "target: axis image < 12 kB (12,000 B) of flash  $verdict ($axis_flash B)"
exit $status
