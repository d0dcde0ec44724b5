#!/usr/bin/env bash
# The one list of system packages fvv needs (Debian 12), installed by name.
# Both README quick-start commands (scripts/demo.sh and scripts/test.sh) call this.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git clang-14 libclang-rt-14-dev
  # core libraries
  libeigen3-dev libglm-dev libopencv-dev nlohmann-json3-dev libtomlplusplus-dev
  libcli11-dev libspdlog-dev libfmt-dev libtinygltf-dev libzstd-dev libtbb-dev
  # GL toolkit (headless EGL on Mesa llvmpipe)
  libegl-dev libgles-dev libgl-dev libopengl-dev libegl-mesa0 libgl1-mesa-dri libgbm-dev
  # capture appliance: Aravis (GigE Vision / USB3 Vision; its pkg-config needs libusb), the
  # fake GigE camera the tests record from (aravis-tools), network namespaces for those tests
  libaravis-dev libusb-1.0-0-dev aravis-tools iproute2 util-linux
  # the daemon's HTTP control API and its systemd integration; the status page's browser test
  libcpp-httplib-dev libsystemd-dev chromium
  # fvv export --format mkv (FFV1 through the ffmpeg program)
  ffmpeg
  # fvv calibrate: Ceres' automatic differentiation (Jet)
  libceres-dev
  # fvv calibrate intrinsics --pattern charuco: OpenCV contrib's aruco module (libopencv-dev
  # pulls it in on Debian 12; named because fvv links opencv_aruco)
  libopencv-contrib-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev python3
  # hardware trigger backends (GPIO through libgpiod, its gpiodetect/gpioinfo tools) and the
  # device emulation their tests and the v4l2 camera's run under
  libgpiod-dev gpiod umockdev libumockdev-dev
  # fvv view's window (GLFW) and the virtual X server its test runs under
  libglfw3-dev xvfb xauth
  # OBJ scenes for the virtual environment (fvv render --scene)
  libtinyobjloader-dev
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  if [[ $(id -u) -ne 0 ]]; then
    echo "fvv: missing packages: ${missing[*]}; run as root or: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
  echo "fvv: installing ${#missing[@]} packages: ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
