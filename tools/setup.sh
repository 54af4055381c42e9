#!/usr/bin/env bash
# Installs every build and run dependency from Debian's archive (run as root on Debian 12).
set -euo pipefail
packages=(build-essential cmake libeigen3-dev libxsimd-dev xtl-dev libfmt-dev doctest-dev
          libbenchmark-dev libtomlplusplus-dev libcli11-dev nlohmann-json3-dev
          libopenmpi-dev openmpi-bin clang libclang-rt-14-dev libomp-dev
          python3 python3-numpy python3-matplotlib python3-scipy)
missing=()
for p in "${packages[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if ((${#missing[@]})); then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
