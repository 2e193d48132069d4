# Benchmarks: programs that print figures, run by the scripts beside them.
add_executable(render_bench render_bench.c)
target_link_libraries(render_bench PRIVATE ibpt_device ibpt_scene ibpt_image m)
add_executable(convergence convergence.c)
target_link_libraries(convergence PRIVATE ibpt_device ibpt_scene ibpt_image m)
# Issue 11: pt against IBPT before and after the PT multiplier map and the
# cheaper LT pass, at equal time, by region (bench/run_convergence_boost.sh).
add_executable(convergence_boost convergence_boost.c)
target_link_libraries(convergence_boost PRIVATE ibpt_device ibpt_scene ibpt_image m)
# Issue 11: each IBPT strategy's variance by 8x8 block against pt's
# (kernels' IBPT_STRATEGY_MASK; bench/results/convergence-blocks-vm.md).
add_executable(strategy_blocks strategy_blocks.c)
target_link_libraries(strategy_blocks PRIVATE ibpt_device ibpt_scene m)
# Optional: ray throughput against Intel Embree 3 (libembree-dev), run by
# run_embree_compare.sh; built only where Embree is installed.
find_library(EMBREE_LIB embree3)
if(EMBREE_LIB)
  add_executable(embree_rays embree_rays.c)
  target_link_libraries(embree_rays PRIVATE ibpt_device ibpt_scene ibpt_image ${EMBREE_LIB} m
    Threads::Threads)
  target_include_directories(embree_rays PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
endif()
add_executable(path_memory path_memory.c)
target_link_libraries(path_memory PRIVATE ibpt_device ibpt_scene ibpt_image m)
# Region means of two EXRs (bench/run_gltf_compare.sh: ibpt against Cycles).
add_executable(exr_regions exr_regions.c)
target_link_libraries(exr_regions PRIVATE ibpt_image)
# Import + compile times and peak memory of one scene (bench/run_scale.sh).
add_executable(scale_import scale_import.c)
target_link_libraries(scale_import PRIVATE ibpt_scene)
# The farm at scale: the real daemon against simulated workers (bench/run_farm_sim.sh).
add_executable(farm_sim farm_sim.c)
target_link_libraries(farm_sim PRIVATE ibpt_fake_worker ibpt_protocol ibpt_image CURL::libcurl PkgConfig::CJSON Threads::Threads m)
# Rays and connections per PT / LT sample by kind, from the kernels' own
# path code on the host (bench/run_path_stats.sh).
add_executable(path_stats path_stats.c)
target_compile_definitions(path_stats PRIVATE IBPT_MIS_RECORD)
target_include_directories(path_stats PRIVATE ${CMAKE_SOURCE_DIR}/kernels ${CMAKE_SOURCE_DIR}/kernels/shared)
target_link_libraries(path_stats PRIVATE ibpt_device ibpt_scene ibpt_image m)
# Issue 11: where an ibpt render's time goes beyond its rays (the map's
# host time, each pass's device time and CPU time per ray; run_ibpt_cost.sh).
add_executable(ibpt_cost ibpt_cost.c)
target_link_libraries(ibpt_cost PRIVATE ibpt_device ibpt_scene m)
# Issue 11: each IBPT pass's variance per pixel and rays per sample by
# multiplier map, for the MSE of any PT:LT split (bench/ratio_split.py).
add_executable(ratio_split ratio_split.c)
target_link_libraries(ratio_split PRIVATE ibpt_device ibpt_scene m)
