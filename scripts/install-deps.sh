#!/bin/sh
# Installs the Debian/Ubuntu packages magcal needs to build, test, benchmark and plot.
# Idempotent: packages already present are left alone, and apt is not touched when nothing is
# missing. Works as root or through sudo.
#
#   ./scripts/install-deps.sh            build, tests, demo, benchmark, plots
#   ./scripts/install-deps.sh --ci       also the reliability tools: clang with libFuzzer and the
#                                        sanitizer runtimes, cross compilers, qemu-user, the
#                                        bare-metal Cortex-M toolchain (C++ headers, no libstdc++
#                                        library: scripts/baremetal.sh); and --python
#   ./scripts/install-deps.sh --python   also the Python tests' tools: a venv in build/python-venv
#                                        (or $MAGCAL_PYTHON_VENV) with python/requirements-test.txt
#                                        (pinned, from PyPI), made with the python3 on PATH. A venv
#                                        and not pip --user: Debian 12 and Ubuntu 23.04+ mark their
#                                        Python externally managed (PEP 668).
set -eu

packages="cmake ninja-build g++ pkg-config libeigen3-dev libgeographiclib-dev catch2 libcli11-dev
nlohmann-json3-dev libbenchmark-dev gnuplot-nox"
python=0
for arg in "$@"; do
  case "$arg" in
    --ci) packages="$packages clang libclang-rt-14-dev g++-aarch64-linux-gnu g++-arm-linux-gnueabihf qemu-user
          gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-dev"
          python=1 ;;
    --python) python=1 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "install-deps.sh: unknown option '$arg'" >&2; exit 2 ;;
  esac
done

# The Python module's headers and venv (Debian's python3 needs both packages; another python3 on
# PATH, e.g. pyenv's, brings its own and ignores them).
if [ "$python" -eq 1 ]; then packages="$packages python3-dev python3-venv"; fi

python_venv() {
  [ "$python" -eq 1 ] || return 0
  root="$(cd "$(dirname "$0")/.." && pwd)"
  venv="${MAGCAL_PYTHON_VENV:-$root/build/python-venv}"
  req="$root/python/requirements-test.txt"
  stamp="$venv/.magcal-requirements"
  if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && cmp -s "$req" "$stamp"; then
    echo "install-deps.sh: python venv $venv up to date"
    return 0
  fi
  echo "install-deps.sh: python venv $venv from $req"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
  cp "$req" "$stamp"
}

missing=""
for p in $packages; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing="$missing $p"
  fi
done
if [ -z "$missing" ]; then
  echo "install-deps.sh: all packages present"
  python_venv
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
  sudo=""
elif command -v sudo >/dev/null 2>&1; then
  sudo="sudo"
else
  echo "install-deps.sh: need root or sudo to install:$missing" >&2
  exit 1
fi
echo "install-deps.sh: installing$missing"
$sudo apt-get update -qq
# shellcheck disable=SC2086
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $missing
python_venv
