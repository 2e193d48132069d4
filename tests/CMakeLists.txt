# One executable per area; labels: unit, integration, slow.
function(ibpt_test name label)
  add_executable(${name} ${name}.c)
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES LABELS ${label}
    ENVIRONMENT "IBPT_SOURCE_DIR=${CMAKE_SOURCE_DIR};IBPT_SHARED_DIR=${CMAKE_SOURCE_DIR}/../shared;ASAN_OPTIONS=detect_leaks=1:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1"
    TIMEOUT 600)
endfunction()


ibpt_test(test_scene unit ibpt_scene)

ibpt_test(test_image unit ibpt_image PkgConfig::PNG)
ibpt_test(test_bsdf unit ibpt_kernel_types m)
target_include_directories(test_bsdf PRIVATE ${CMAKE_SOURCE_DIR}/kernels)

if(IBPT_FUZZ)
  add_subdirectory(fuzz)
endif()

ibpt_test(test_bvh unit ibpt_scene m)
target_include_directories(test_bvh PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
ibpt_test(test_kernels unit ibpt_device ibpt_scene ibpt_image m)
target_include_directories(test_kernels PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
ibpt_test(test_render integration ibpt_device ibpt_scene ibpt_image m)
target_include_directories(test_render PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
ibpt_test(test_mis unit ibpt_device ibpt_scene ibpt_image m)
target_include_directories(test_mis PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
ibpt_test(test_agreement integration ibpt_device ibpt_scene ibpt_image m)
target_include_directories(test_agreement PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
ibpt_test(test_protocol unit ibpt_protocol ibpt_kernel_types)

# The farm, end to end: real daemon and worker processes.
add_executable(test_farm test_farm.c)
target_include_directories(test_farm PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/kernels)
target_link_libraries(test_farm PRIVATE ibpt_device ibpt_scene ibpt_image ibpt_protocol CURL::libcurl PkgConfig::CJSON m)
add_test(NAME test_farm COMMAND test_farm $<TARGET_FILE:ibpt-daemon> $<TARGET_FILE:ibpt-worker>)
set_tests_properties(test_farm PROPERTIES LABELS integration TIMEOUT 900
  ENVIRONMENT "IBPT_SOURCE_DIR=${CMAKE_SOURCE_DIR};ASAN_OPTIONS=detect_leaks=0:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
ibpt_test(test_client unit ibpt_client ibpt_protocol ibpt_kernel_types PkgConfig::CJSON)
target_include_directories(test_client PRIVATE ${CMAKE_SOURCE_DIR}/client)
add_test(NAME test_deploy COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_deploy.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties(test_deploy PROPERTIES LABELS unit TIMEOUT 900)

# Crashes and restarts of workers and daemon while a job renders.
add_executable(test_faults test_faults.c)
target_include_directories(test_faults PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/kernels)
target_link_libraries(test_faults PRIVATE ibpt_device ibpt_scene ibpt_image ibpt_protocol CURL::libcurl PkgConfig::CJSON m)
add_test(NAME test_faults COMMAND test_faults $<TARGET_FILE:ibpt-daemon> $<TARGET_FILE:ibpt-worker>)
set_tests_properties(test_faults PROPERTIES LABELS integration TIMEOUT 600
  ENVIRONMENT "IBPT_SOURCE_DIR=${CMAKE_SOURCE_DIR};ASAN_OPTIONS=detect_leaks=0:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")

# Hostile and broken peers (fake workers speaking the wire protocol) against a real daemon.
add_executable(test_hostile test_hostile.c)
target_include_directories(test_hostile PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(test_hostile PRIVATE ibpt_protocol ibpt_image CURL::libcurl PkgConfig::CJSON m)
add_test(NAME test_hostile COMMAND test_hostile $<TARGET_FILE:ibpt-daemon> $<TARGET_FILE:ibpt-worker>)
set_tests_properties(test_hostile PROPERTIES LABELS integration TIMEOUT 900
  ENVIRONMENT "IBPT_SOURCE_DIR=${CMAKE_SOURCE_DIR};ASAN_OPTIONS=detect_leaks=0:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")

# The daemon's assignment model, without sockets (daemon/assignments.c).
add_executable(test_scheduler test_scheduler.c ${CMAKE_SOURCE_DIR}/daemon/assignments.c)
target_include_directories(test_scheduler PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/daemon)
target_link_libraries(test_scheduler PRIVATE ibpt_protocol PkgConfig::LIBUV)
add_test(NAME test_scheduler COMMAND test_scheduler)
set_tests_properties(test_scheduler PROPERTIES LABELS unit TIMEOUT 300)
# Pre-auth floods and slowloris peers on both ports while a real job finishes (bounded, about a minute).
add_test(NAME test_flood COMMAND test_hostile $<TARGET_FILE:ibpt-daemon> $<TARGET_FILE:ibpt-worker>)
set_tests_properties(test_flood PROPERTIES LABELS slow TIMEOUT 600
  ENVIRONMENT "IBPT_HOSTILE_ONLY=flood;IBPT_SOURCE_DIR=${CMAKE_SOURCE_DIR};ASAN_OPTIONS=detect_leaks=0:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
