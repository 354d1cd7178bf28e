#!/usr/bin/env bash
# Installs every Debian package zsnav uses, when one is missing.
set -euo pipefail
pkgs=(
  build-essential cmake pkg-config git
  libeigen3-dev libopenblas-dev libhdf5-dev hdf5-tools libceres-dev libsuitesparse-dev libgraphblas-dev
  libboost-graph-dev libboost-program-options-dev nlohmann-json3-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libopencv-dnn-dev libopencv-videoio-dev
  libosmesa6-dev libgtest-dev libgmock-dev pybind11-dev python3-dev libopenmpi-dev openmpi-bin
  python3 python3-h5py python3-networkx python3-numpy
)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "deps: installing ${missing[*]}" >&2
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
