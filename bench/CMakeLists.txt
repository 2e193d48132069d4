# Benchmarks: programs that print figures, run by the scripts beside them.
add_executable(render_bench render_bench.c)
target_link_libraries(render_bench PRIVATE ibpt_worker ibpt_protocol m)
add_executable(convergence convergence.c)
target_link_libraries(convergence PRIVATE ibpt_worker ibpt_protocol m)
