#!/bin/sh
# Prints the compiler and linker flags of a LibTorch, read from its CMake
# config (TorchConfig.cmake), one per line: CXXFLAGS=..., INCLUDES=..., LIBDIR=...
# Usage: libtorch-flags.sh [PREFIX]   (PREFIX: a LibTorch directory, e.g. .../site-packages/torch)
set -e
prefix="$1"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cat > "$work/CMakeLists.txt" <<'CMAKE'
cmake_minimum_required(VERSION 3.13)
project(libtorch_probe CXX)
find_package(Torch REQUIRED)
get_filename_component(libdir "${TORCH_LIBRARY}" DIRECTORY)
file(WRITE "${CMAKE_BINARY_DIR}/flags.txt"
  "CXXFLAGS=${TORCH_CXX_FLAGS}\nINCLUDES=${TORCH_INCLUDE_DIRS}\nLIBDIR=${libdir}\n")
CMAKE
if [ -n "$prefix" ]; then
  set -- "-DCMAKE_PREFIX_PATH=$prefix/share/cmake;$prefix"
else
  set --
fi
if ! cmake -S "$work" -B "$work/b" "$@" > "$work/log" 2>&1; then
  echo "LibTorch not found through its CMake config (prefix: '${prefix:-system}'):" >&2
  tail -20 "$work/log" >&2
  exit 1
fi
cat "$work/b/flags.txt"
