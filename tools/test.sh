#!/usr/bin/env bash
# Builds and runs all tests: the release suite, the sanitizer (ASan + UBSan) subset, the race check
# of the OpenMP loops (ThreadSanitizer + Archer, clang), then 60 s of fuzzing the case-file reader
# (libFuzzer).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
cmake --preset release >/dev/null
cmake --build --preset release -j "$jobs"
ctest --preset release -j "$jobs" -LE long
cmake --preset sanitize >/dev/null
cmake --build --preset sanitize -j "$jobs"
ctest --preset sanitize -j "$jobs"
cmake --preset threads >/dev/null
cmake --build --preset threads -j "$jobs"
ctest --preset threads
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j "$jobs"
ctest --preset fuzz
