#!/usr/bin/env bash
# Installs every Debian package erlvlm needs (idempotent; run as root or with sudo) and builds
# the project in build/. Usage: scripts/setup.sh [--no-build] [--with-slurm]
# --with-slurm also installs Slurm and munge for the sweep's Slurm test (CI does; the test skips
# without them). Left out by default: Debian's packages set up cluster daemons on install.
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
  libhdf5-dev python3-h5py                    # demonstration datasets (robomimic HDF5); h5py writes a test's fixture
  libgtest-dev libgmock-dev libbenchmark-dev  # tests and benchmarks
  gnuplot-nox                                 # report plots
  pybind11-dev python3-dev python3-numpy      # the Python module (import erlvlm), for /usr/bin/python3
  python3-pytest                              # its tests
  python3-torch python3-pil                   # similarity tests' TorchScript fixtures and bench_similarity's ViT
)

build=true
for arg in "$@"; do
  case "$arg" in
    --no-build) build=false ;;
    --with-slurm) PACKAGES+=(slurm-wlm munge) ;;  # the Slurm backend's test: a local single-node Slurm
    *) echo "setup: unknown option $arg (--no-build, --with-slurm)" >&2; exit 2 ;;
  esac
done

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

[ "$build" = false ] && exit 0
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
# Torch translation units need ~1.5 GB each; 2 jobs fit the smallest machines we support.
cmake --build build -j "${ERLVLM_BUILD_JOBS:-$(nproc)}"
echo "setup: built build/erlvlm"

# `import erlvlm` for Debian's python3: a .pth file in its site folder for local packages
# (/usr/local/lib/python3.X/dist-packages) names build/python, where the module is built.
# Remove that file to undo; docs/PYTHON.md.
if [ -d build/python/erlvlm ]; then
  site=$(/usr/bin/python3 -c "import sysconfig; print(sysconfig.get_path('purelib'))")
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO mkdir -p "$site"
  echo "$(pwd)/build/python" | $SUDO tee "$site/erlvlm.pth" >/dev/null
  /usr/bin/python3 -c "import erlvlm" && echo "setup: import erlvlm works ($site/erlvlm.pth)"
fi
