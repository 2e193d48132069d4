# One executable per area. Labels: `unit` or `integration`, plus `opencl`
# (needs an OpenCL device; skipped, exit code 77, where none is listed),
# `network` (starts servers or processes on 127.0.0.1) and `slow`.
# Timeouts are budgets: a test that needs more has become too slow.
#
# Sanitizer options: leak checks are on for the test executables and, in
# the farm tests, for the daemon and worker processes they start
# (IBPT_CHILD_ASAN_OPTIONS, applied by tests/farm_util.h; the OpenCL
# driver's own allocations are suppressed in lsan.supp).
set(IBPT_TEST_ENV
  "IBPT_SOURCE_DIR=${CMAKE_SOURCE_DIR}"
  "IBPT_SHARED_DIR=${CMAKE_SOURCE_DIR}/../shared"
  "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1"
  "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp:print_suppressions=0"
  "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1"
  "TSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/tsan.supp:halt_on_error=1:second_deadlock_stack=1")

#   ibpt_test(NAME LABELS l... LIBS lib... [ARGS a...] [ENV k=v...] [TIMEOUT s] [CASE c])
# builds NAME.c (once) and adds a CTest entry NAME, or NAME.CASE running
# `NAME CASE`.
function(ibpt_test name)
  cmake_parse_arguments(T "" "TIMEOUT;CASE" "LABELS;LIBS;ARGS;ENV" ${ARGN})
  if(NOT TARGET ${name})
    add_executable(${name} ${name}.c)
    target_link_libraries(${name} PRIVATE ${T_LIBS})
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/kernels)
  endif()
  set(test ${name})
  if(T_CASE)
    set(test ${name}.${T_CASE})
    list(PREPEND T_ARGS ${T_CASE})
  endif()
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 300)
  endif()
  add_test(NAME ${test} COMMAND ${name} ${T_ARGS})
  set_tests_properties(${test} PROPERTIES LABELS "${T_LABELS}" TIMEOUT ${T_TIMEOUT}
    SKIP_RETURN_CODE 77 ENVIRONMENT "${IBPT_TEST_ENV};${T_ENV}")
endfunction()

# The farm tests: real daemon and worker processes. The test executable
# itself holds libcurl's and the OpenCL driver's globals, so its own leak
# check is off; the processes it starts are checked.
set(IBPT_FARM_ENV
  "ASAN_OPTIONS=detect_leaks=0:abort_on_error=1"
  "IBPT_CHILD_ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:exitcode=23")
if(IBPT_TSAN)
  # ThreadSanitizer in those processes: they go on after a report and exit
  # 66; their reports go to files that fail the test at its exit, even
  # from a process it killed (tests/farm_util.h).
  list(APPEND IBPT_FARM_ENV
    "IBPT_CHILD_TSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/tsan.supp:halt_on_error=0:exitcode=66:second_deadlock_stack=1"
    "IBPT_CHILD_SANITIZER_LOG=${CMAKE_CURRENT_BINARY_DIR}/sanitizer-logs")
endif()
set(IBPT_FARM_ARGS $<TARGET_FILE:ibpt-daemon> $<TARGET_FILE:ibpt-worker>)
set(IBPT_FARM_LIBS ibpt_device ibpt_scene ibpt_image ibpt_protocol CURL::libcurl PkgConfig::CJSON m)

ibpt_test(test_scene LABELS unit LIBS ibpt_scene)
ibpt_test(test_scene CASE shared LABELS unit)
ibpt_test(test_gltf LABELS unit LIBS ibpt_scene PkgConfig::CJSON)
ibpt_test(test_animation LABELS unit LIBS ibpt_scene PkgConfig::CJSON m)
ibpt_test(test_image LABELS unit LIBS ibpt_image PkgConfig::PNG)
ibpt_test(test_bsdf LABELS unit LIBS ibpt_kernel_types m)
ibpt_test(test_bvh LABELS unit LIBS ibpt_scene m)
ibpt_test(test_protocol LABELS unit LIBS ibpt_protocol ibpt_kernel_types)
# The framed libuv connection and the listen helper on loopback (protocol/conn.c, listen.c).
ibpt_test(test_conn LABELS unit network LIBS ibpt_conn PkgConfig::LIBUV TIMEOUT 300)
ibpt_test(test_client LABELS unit network LIBS ibpt_client ibpt_protocol ibpt_kernel_types PkgConfig::CJSON)
target_include_directories(test_client PRIVATE ${CMAKE_SOURCE_DIR}/client)
ibpt_test(test_kernels LABELS unit opencl LIBS ibpt_device ibpt_scene ibpt_image m)
# The GPUs' traversal (4-wide tree, lanes looped) in a CPU device's kernels,
# beside the CPUs' own (8-wide tree, float8): both layouts against brute force.
add_test(NAME test_kernels.gpu_form COMMAND test_kernels)
set_tests_properties(test_kernels.gpu_form PROPERTIES LABELS "unit;opencl" TIMEOUT 300
  SKIP_RETURN_CODE 77 ENVIRONMENT "${IBPT_TEST_ENV};IBPT_KERNEL_DEFINES=-DIBPT_NO_CPU_SIMD")
ibpt_test(test_splat LABELS unit opencl LIBS ibpt_device ibpt_scene ibpt_image m)
ibpt_test(test_regen LABELS unit opencl LIBS ibpt_device ibpt_scene ibpt_image m TIMEOUT 600)
ibpt_test(test_sampler LABELS unit LIBS m)
ibpt_test(test_progress LABELS unit LIBS ibpt_base TIMEOUT 60)
ibpt_test(test_base LABELS unit LIBS ibpt_base TIMEOUT 60)
ibpt_test(test_mis LABELS unit LIBS ibpt_device ibpt_scene ibpt_image m)
ibpt_test(test_render LABELS integration opencl LIBS ibpt_device ibpt_scene ibpt_image m TIMEOUT 600)
ibpt_test(test_agreement LABELS integration opencl LIBS ibpt_device ibpt_scene ibpt_image m TIMEOUT 600)

# ibpt-render's command line: outputs by extension, refusals before rendering, the bar.
add_test(NAME test_render_cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_render_cli.sh $<TARGET_FILE:ibpt-render>
  ${CMAKE_SOURCE_DIR})
set_tests_properties(test_render_cli PROPERTIES LABELS "integration;opencl" TIMEOUT 300 ENVIRONMENT "${IBPT_TEST_ENV}")

# The farm, end to end.
ibpt_test(test_farm LABELS integration opencl network LIBS ${IBPT_FARM_LIBS}
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 900)
# The ratio auto checks on a machine where one technique runs 3x slower
# (IBPT_FAULT_SLOW_PASS, device/device.c): the class of CI's failure, a
# result that depends on the relative speed of the techniques.
add_test(NAME test_render.ratio_auto_lt_slow COMMAND test_render)
set_tests_properties(test_render.ratio_auto_lt_slow PROPERTIES LABELS "integration;opencl" TIMEOUT 300
  SKIP_RETURN_CODE 77 ENVIRONMENT "${IBPT_TEST_ENV};IBPT_TEST_ONLY=ratio_auto;IBPT_FAULT_SLOW_PASS=lt:3")
add_test(NAME test_farm.ratio_auto_pt_slow COMMAND test_farm ${IBPT_FARM_ARGS})
set_tests_properties(test_farm.ratio_auto_pt_slow PROPERTIES LABELS "integration;opencl;network" TIMEOUT 300
  SKIP_RETURN_CODE 77 ENVIRONMENT "${IBPT_TEST_ENV};${IBPT_FARM_ENV};IBPT_TEST_ONLY=ratio;IBPT_FAULT_SLOW_PASS=pt:3")
# Crashes and restarts of workers and daemon while a job renders.
ibpt_test(test_faults LABELS integration opencl network LIBS ${IBPT_FARM_LIBS} ibpt_daemon_state PkgConfig::SQLITE
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 900)

# Job lifecycle (issue 12): pause/resume with exact counts, across a restart.
ibpt_test(test_lifecycle LABELS integration opencl network LIBS ${IBPT_FARM_LIBS}
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 900)

# Continue, finished sums on disk, paused time (issue 12): exact counts and clean images, kills at each step.
ibpt_test(test_continue LABELS integration opencl network LIBS ${IBPT_FARM_LIBS} PkgConfig::SQLITE
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 900)

# Worker admin states and job logs across kill -9, the schema 3 -> 4 migration.
# The status of an animation (frame group): per frame, the group's progress and ETA.
ibpt_test(test_persist LABELS integration opencl network LIBS ${IBPT_FARM_LIBS} ibpt_daemon_state PkgConfig::SQLITE
  ARGS ${IBPT_FARM_ARGS} $<TARGET_FILE:ibpt> ENV ${IBPT_FARM_ENV} TIMEOUT 600)

# Animations (issue 12 item 2): 4 frames over 2 workers, a restart mid-way.
ibpt_test(test_frames LABELS integration opencl network LIBS ${IBPT_FARM_LIBS} PkgConfig::SQLITE
  ARGS ${IBPT_FARM_ARGS} $<TARGET_FILE:ibpt> $<TARGET_FILE:ibpt-render> ENV ${IBPT_FARM_ENV} TIMEOUT 600)
# Operating the farm (issue 12, item 7): tags and requirements, drain and
# disable, SIGHUP token reload, JSON logs; promtool on both /metrics.
ibpt_test(test_ops CASE farm LABELS integration opencl network LIBS ${IBPT_FARM_LIBS}
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 600)
ibpt_test(test_ops CASE promtool LABELS integration opencl network
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 600)
target_compile_definitions(test_ops PRIVATE IBPT_TEST_VERSION="${PROJECT_VERSION}")

# Installation, systemd units and the container recipe.
add_test(NAME test_deploy COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_deploy.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties(test_deploy PROPERTIES LABELS "unit;network;slow" TIMEOUT 900 SKIP_RETURN_CODE 77)

if(IBPT_FUZZ)
  add_subdirectory(fuzz)
endif()

# Submissions read in an isolated child: crash, limits, sandbox, mesh classes.
ibpt_test(test_import LABELS integration network
  LIBS ibpt_scene ibpt_client ibpt_protocol CURL::libcurl PkgConfig::CJSON Threads::Threads m
  ARGS ${IBPT_FARM_ARGS} ENV POCL_DEVICES=pthread TIMEOUT 600)
target_include_directories(test_import PRIVATE ${CMAKE_SOURCE_DIR}/scene)

# Fake workers: the worker side of the wire protocol, on the protocol
# library, for test_daemon_http, test_hostile and bench/farm_sim.
add_library(ibpt_fake_worker STATIC fake_worker.c)
target_link_libraries(ibpt_fake_worker PUBLIC ibpt_protocol Threads::Threads m)
target_include_directories(ibpt_fake_worker PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

# The HTTP side against hostile use (issue 9): image downloads, the memory
# budget, the rate limiter, names, strict queries, disk errors.
ibpt_test(test_daemon_http LABELS integration network
  LIBS ibpt_fake_worker ibpt_image ibpt_protocol ibpt_kernel_types CURL::libcurl PkgConfig::CJSON Threads::Threads m
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 600)
target_sources(test_daemon_http PRIVATE ${CMAKE_SOURCE_DIR}/daemon/ratelimit.c ${CMAKE_SOURCE_DIR}/daemon/query.c)

# Idle HTTP connections filling the cap are evicted; header and idle timeouts (issue 9).
ibpt_test(test_http_idle LABELS integration network LIBS CURL::libcurl PkgConfig::CJSON Threads::Threads m
  ARGS $<TARGET_FILE:ibpt-daemon> ENV ${IBPT_FARM_ENV} TIMEOUT 300)

# The daemon's state files (issue 9: items 2, 13): the loaders' pure parsers.
ibpt_test(test_state LABELS unit LIBS ibpt_daemon_state ibpt_scene ibpt_kernel_types OpenSSL::Crypto m)

# Hostile and broken peers (fake workers speaking the wire protocol) against a real daemon.
ibpt_test(test_hostile LABELS integration network LIBS ibpt_fake_worker ibpt_protocol ibpt_image CURL::libcurl PkgConfig::CJSON m
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 900)
# Pre-auth floods and slowloris peers on both ports while a real job finishes (bounded, about a minute).
add_test(NAME test_flood COMMAND test_hostile ${IBPT_FARM_ARGS})
set_tests_properties(test_flood PROPERTIES LABELS "integration;network;slow" TIMEOUT 600 SKIP_RETURN_CODE 77
  ENVIRONMENT "${IBPT_TEST_ENV};${IBPT_FARM_ENV};IBPT_HOSTILE_ONLY=flood")
# The daemon's assignment model, without sockets (daemon/assignments.c).
ibpt_test(test_scheduler LABELS unit LIBS ibpt_protocol PkgConfig::LIBUV m)
target_sources(test_scheduler PRIVATE ${CMAKE_SOURCE_DIR}/daemon/assignments.c)
target_include_directories(test_scheduler PRIVATE ${CMAKE_SOURCE_DIR}/daemon)

# The event stream (GET /api/v1/events): order of events, auth, a slow
# reader dropped, the client cap, shutdown with streams open.
ibpt_test(test_events LABELS integration opencl network
  LIBS CURL::libcurl PkgConfig::CJSON Threads::Threads m
  ARGS ${IBPT_FARM_ARGS} ENV ${IBPT_FARM_ENV} TIMEOUT 600)

# The status page at / in headless Chromium (DevTools protocol over a
# pipe, Python's standard library only): token, progress, preview, cancel;
# writes the screenshot web-ui.png here (docs/web-ui.png is one). Skipped
# (77) without Chromium.
add_test(NAME test_web_ui COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_web_ui.py
  $<TARGET_FILE:ibpt-daemon> $<TARGET_FILE:ibpt-worker> ${CMAKE_CURRENT_BINARY_DIR}/web-ui.png)
set_tests_properties(test_web_ui PROPERTIES LABELS "integration;opencl;network;slow" TIMEOUT 480
  SKIP_RETURN_CODE 77 ENVIRONMENT "${IBPT_TEST_ENV}")

# Random kill -9 and SIGSTOP of the daemon and the workers over a series of
# jobs (issue 9's chaos test): 20 rounds, 6 under the sanitizers (slower).
if(IBPT_ASAN OR IBPT_TSAN)
  set(IBPT_CHAOS_ROUNDS 6)
else()
  set(IBPT_CHAOS_ROUNDS 20)
endif()
ibpt_test(test_chaos LABELS integration opencl network slow LIBS ${IBPT_FARM_LIBS}
  ARGS ${IBPT_FARM_ARGS} ${IBPT_CHAOS_ROUNDS} ENV ${IBPT_FARM_ENV} TIMEOUT 900)
