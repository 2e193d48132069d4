#!/usr/bin/env bash
# Installs the packages and runs the whole test suite twice: a plain
# optimised build, then a build under AddressSanitizer and
# UndefinedBehaviorSanitizer; then the daemon and worker tests under
# ThreadSanitizer; then the libFuzzer targets for a bounded time over
# their corpora. Ends with one summary line over all runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install-deps.sh
jobs=$(nproc)
# Two PoCL CPU devices, so that multi-device code runs on a machine without GPUs.
export POCL_DEVICES=${POCL_DEVICES:-"pthread pthread"}
passed=0
failed=0
run_ctest() {
  local dir=$1; shift
  local log
  log=$(mktemp)
  # Kernel binaries are cached per build tree, so that runs do not share a cache.
  set +e
  IBPT_CACHE_DIR="$PWD/$dir/kernel-cache" ctest --test-dir "$dir" --output-on-failure -j"$jobs" "$@" 2>&1 | tee "$log"
  local rc=${PIPESTATUS[0]}
  set -e
  local line total nfail
  line=$(grep -E "tests passed, [0-9]+ tests? failed out of [0-9]+" "$log" | tail -n 1 || true)
  total=$(sed -E 's/.*out of ([0-9]+).*/\1/' <<<"$line")
  nfail=$(sed -E 's/.*passed, ([0-9]+) tests? failed.*/\1/' <<<"$line")
  rm -f "$log"
  if [ -z "$line" ]; then echo "ctest in $dir ran no test"; failed=$((failed + 1)); return; fi
  passed=$((passed + total - nfail))
  failed=$((failed + nfail))
  if [ "$rc" -ne 0 ] && [ "$nfail" -eq 0 ]; then failed=$((failed + 1)); fi
}
echo "== plain build"
# Release, the configuration deploy/demo.sh installs: its -O3 warnings
# (maybe-uninitialized) are errors there, and nothing else builds it.
cmake -S . -B build-test -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-test -j"$jobs"
run_ctest build-test
echo "== AddressSanitizer + UndefinedBehaviorSanitizer"
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DIBPT_SANITIZE=ON > /dev/null
cmake --build build-asan -j"$jobs"
run_ctest build-asan
echo "== ThreadSanitizer: the daemon and the worker"
# The daemon's loop against libuv's thread pool (RESULT decoding, image
# encodes, checkpoints, scene frames, imports and their child list) and the
# worker's device and packer threads against its loop: the tests that drive
# those (real and fake workers, image downloads while results merge,
# hostile peers, the event stream, the import children, the worker's
# --metrics reading its devices' counters) plus the assignment model. Not test_faults and test_lifecycle (clean under TSan,
# but 5 and 1.5 minutes there), the render and agreement tests (one host
# thread per device, as in test_farm), nor the slow-labelled ones. Reports
# of the started daemons and workers fail the tests too
# (tests/farm_util.h). test_daemon_http's image tests on 256^2 films:
# every access costs several times more. About 3 min here (README, Tests).
cmake -S . -B build-tsan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DIBPT_TSAN=ON > /dev/null
cmake --build build-tsan -j"$jobs" --target ibpt-daemon ibpt-worker test_scheduler test_daemon_http test_hostile \
  test_events test_farm test_import test_ops test_conn
IBPT_TEST_IMAGE_SIDE=256 run_ctest build-tsan \
  -R '^(test_scheduler|test_daemon_http|test_hostile|test_events|test_farm|test_import|test_ops\.farm|test_conn)$'
echo "== fuzz targets (bounded time, clang libFuzzer)"
CC=clang cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DIBPT_FUZZ=ON > /dev/null
cmake --build build-fuzz -j"$jobs" --target fuzz_blob fuzz_scene fuzz_frame fuzz_bundle fuzz_exr fuzz_hdr fuzz_png fuzz_jpeg fuzz_mesh fuzz_gltf fuzz_query fuzz_checkpoint fuzz_state_scene fuzz_cookie fuzz_joblog fuzz_sse fuzz_httphead
run_ctest build-fuzz -R '^fuzz_'
echo "== GPU compile check (offline nvptx64 and amdgcn compilers; no GPU needed)"
if bash bench/gpu_compile_check.sh build-test build-test/gpu-compile.md; then
  passed=$((passed + 1))
else
  echo "GPU compile check failed"
  failed=$((failed + 1))
fi
echo "all runs: $passed passed, $failed failed"
[ "$failed" -eq 0 ]
