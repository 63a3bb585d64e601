#!/usr/bin/env bash
# Installs every Debian package erlvlm needs (idempotent; run as root or with sudo) and builds
# the project in build/. Usage: scripts/setup.sh [--no-build]
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  libtorch-dev libopenblas0-pthread          # tensors/autograd; OpenBLAS (without it: reference BLAS, ~8x slower)
  libdnnl-dev                                 # oneDNN (libtorch's own) called directly: the policies' sgemm
  libmujoco-dev libqhull-dev                  # physics (find_package(mujoco) needs qhull's headers)
  libegl-dev libegl-mesa0 libgl1-mesa-dri libgl-dev  # headless EGL rendering (Mesa here, NVIDIA on a GPU box)
  libcpp-httplib-dev libssl-dev openssl       # VLM HTTP(S) clients and the tests' local (TLS) servers
  nlohmann-json3-dev libyaml-cpp-dev libcli11-dev libfmt-dev libspdlog-dev
  libstb-dev                                  # PNG/JPEG decode and encode
  libzstd-dev                                 # compressed frames in the replay store
  libgtest-dev libgmock-dev libbenchmark-dev  # tests and benchmarks
  gnuplot-nox                                 # report plots
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  # Recommends stay on: gnuplot needs its fonts, Mesa its drivers.
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
# Debian's libtorch links libblas.so.3: make sure the alternative points at OpenBLAS (pthread).
blas=/usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3
if [ -e "$blas" ] && command -v update-alternatives >/dev/null; then
  update-alternatives --set libblas.so.3-x86_64-linux-gnu "$blas" >/dev/null 2>&1 || true
fi

[ "${1:-}" = "--no-build" ] && exit 0
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
# Torch translation units need ~1.5 GB each; 2 jobs fit the smallest machines we support.
cmake --build build -j "${ERLVLM_BUILD_JOBS:-$(nproc)}"
echo "setup: built build/erlvlm"
