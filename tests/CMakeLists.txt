# The test suite: each case of each program is one ctest test, module.case.
# Labels: `pool` marks the tests that exercise the worker pool, `threads`
# those that run threads of their own (the ThreadSanitizer job runs both),
# `data` the ones that need ../shared/volumes.

# nb_program(name source.c): a test program, test_<name>.
function(nb_program name source)
  add_executable(test_${name} ${source})
  target_link_libraries(test_${name} PRIVATE nb_cli)
  target_include_directories(test_${name} PRIVATE ${CMAKE_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR})
endfunction()

# nb_cases(module program CASES case... [LABELS label...])
function(nb_cases module program)
  cmake_parse_arguments(T "" "" "CASES;LABELS" ${ARGN})
  foreach(c IN LISTS T_CASES)
    add_test(NAME ${module}.${c} COMMAND test_${program} ${c})
    set_tests_properties(${module}.${c} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300 LABELS "${T_LABELS}")
  endforeach()
endfunction()

nb_program(interval test_interval.c)
nb_cases(interval interval CASES table_double table_embree random_rays_end_on_the_box)

nb_program(sample test_sample.c)
nb_cases(sample sample CASES texel_centres_are_texels midpoints_are_means
         outside_the_centres_clamps matches_opengl_everywhere mip_levels_average
         one_texel_grid_is_constant fractional_levels_blend)

nb_program(stages test_stages.c)
nb_cases(stages stages CASES stage1_is_the_chord_over_4 stage2_is_one_minus_exp
         stage3_samples_the_midpoint stage4_on_a_constant_grid_is_stage2
         stage4_is_exact_on_a_linear_ramp stage4_converges_at_second_order
         stage5_constant_box_closed_form stage5_tends_to_the_integral
         stage7_is_stage6_per_channel shadow_lod_reads_coarser_levels)

nb_program(render test_render.c)
target_compile_definitions(test_render PRIVATE NB_PROCEDURAL_HASH=0x1ebc5c05755de7c8ull)
nb_cases(render render CASES camera_matches_the_matrix_inverse procedural_cloud_is_deterministic
         kernels_match_reference bad_requests_are_refused)
nb_cases(pool render CASES threads_and_tiles_change_no_pixel a_renderer_renders_many_frames
         tiles_rendered_in_parts_make_the_frame
         frames_can_be_cancelled occlusion_bake_can_be_cancelled
         cache_rebuilds_only_what_changed workers_own_their_cache_lines LABELS pool)

nb_program(passes test_passes.c)
nb_cases(passes passes CASES stage4_converges_with_passes stage5_constant_box_is_exact_at_any_offset
         offsets_are_the_pixels_own light_gain_follows_the_roughness
         light_correction_takes_off_the_bias jensen_override_is_checked)
nb_cases(pool passes CASES passes_follow_the_reference_whatever_the_threads
         accumulated_passes_equal_spp LABELS pool)

nb_program(temporal test_temporal.c)
nb_cases(temporal temporal CASES depths_follow_the_reference bad_requests_are_refused)
nb_cases(pool temporal CASES still_frames_are_spp_k no_ghost_behind_a_moving_edge
         threads_and_tiles_change_no_byte a_history_written_late_is_the_same LABELS pool)

nb_program(framing test_framing.c)
nb_cases(framing framing CASES the_practice_keeps_its_camera the_scale_is_the_least_power_of_two
         a_moved_larger_box_renders_the_same own_units_are_brought_to_the_practice
         densities_scale_as_sigma_does
         the_target_moves_the_camera)

nb_program(skip test_skip.c)
target_compile_definitions(test_skip PRIVATE NB_DATA_DIR="${NB_DATA_DIR}")
nb_cases(skip skip CASES occupancy_marks_exactly_what_fetches_read long_jumps_over_a_sparse_grid
         bricks_give_the_same_frames)
nb_cases(pool skip CASES frames_are_the_same_on_the_procedural_cloud LABELS pool)
nb_cases(data skip CASES frames_are_the_same_on_the_data_sets LABELS data)

nb_program(paths test_paths.c)
nb_cases(paths paths CASES early_termination_stays_within_its_bound
         light_volume_matches_the_light_rays light_volume_kernels_match_the_reference
         deep_shadow_map_converges ambient_occlusion_scales_the_ambient_light
         footprint_drops_only_pixels_that_miss)
nb_cases(pool paths CASES light_volume_is_kept_across_frames
         accumulation_restarts_when_a_path_changes LABELS pool)

nb_program(volume test_volume.c)
target_compile_definitions(test_volume PRIVATE NB_DATA_DIR="${NB_DATA_DIR}")
nb_cases(volume volume CASES a_good_header_loads float_grids_load_in_either_byte_order
         lying_headers_are_clear_errors the_search_path_finds_data create_checks_its_arguments
         open_picks_the_reader)
nb_cases(data volume CASES the_practices_data_sets_load LABELS data)

nb_program(image test_image.c)
nb_cases(image image CASES png_clamps_and_rounds_to_8_bits exr_keeps_floats_and_alpha
         failed_writes_leave_no_file direct_writers_match_openimageio
         other_formats_go_through_openimageio rewrites_keep_the_mode)

nb_program(vdb test_vdb.c)
target_compile_definitions(test_vdb PRIVATE NB_DATA_DIR="${NB_DATA_DIR}")
nb_cases(vdb vdb CASES a_grid_reads_back_the_same a_vdb_renders_the_nrrd_image
         odd_files_are_refused the_memory_limit_names_the_way_out the_occupancy_is_the_grids_own
         only_the_rendered_grid_is_read edges_are_openvdbs a_corpus_opens_framed
         a_sparse_grid_is_kept_as_bricks convert_keeps_the_source)
nb_cases(data vdb CASES data_sets_as_vdb LABELS data)
set_tests_properties(vdb.odd_files_are_refused PROPERTIES
                     ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")

nb_program(output test_output.c)
nb_cases(output output CASES a_full_disk_keeps_the_old_file a_real_full_disk_keeps_the_old_file
         symlinks_are_written_through links_and_modes_stay devices_stay_devices
         outputs_go_in_together temporaries_can_be_removed_at_once)

add_test(NAME cli.bad_values_exit_2_and_write_nothing COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh $<TARGET_FILE:nimbus_cmd>)
set_tests_properties(cli.bad_values_exit_2_and_write_nothing PROPERTIES TIMEOUT 300)
add_test(NAME cli.convert_and_info COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/convert_test.sh $<TARGET_FILE:nimbus_cmd>)
set_tests_properties(cli.convert_and_info PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77
                     ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
add_test(NAME cli.hostile_files COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/hostile_test.sh $<TARGET_FILE:nimbus_cmd>
         $<TARGET_FILE:nimbus-frames> "${NB_SANITIZE}")
set_tests_properties(cli.hostile_files PROPERTIES TIMEOUT 300)
add_test(NAME cli.hostile_round_3 COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/hostile3_test.sh
         $<TARGET_FILE:nimbus_cmd> $<TARGET_FILE:nimbus-sweep> "${NB_SANITIZE}")
set_tests_properties(cli.hostile_round_3 PROPERTIES TIMEOUT 300
                     ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")

add_test(NAME perf.orbit_measures_both_modes COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/orbit_test.sh
         $<TARGET_FILE:nimbus-frames>)
set_tests_properties(perf.orbit_measures_both_modes PROPERTIES TIMEOUT 300)

nb_program(accuracy test_accuracy.c)
target_compile_definitions(test_accuracy PRIVATE NB_DATA_DIR="${NB_DATA_DIR}")
nb_cases(accuracy accuracy CASES procedural_cloud)
nb_cases(accuracy_data accuracy CASES data_sets LABELS data)

nb_program(extremes test_extremes.c)
nb_cases(extremes extremes CASES coefficients step_counts long_sums_stay_accurate empty_and_full_grids
         opacity_at_tiny_and_huge_tau cameras_at_the_edges tiny_and_huge_boxes lights_along_every_axis
         small_and_odd_grids light_paths_and_stopping hdr_light_to_exr_and_png
         float_grids_at_the_extremes exp_is_within_its_ulps)

nb_program(alloc test_alloc.c)
nb_cases(alloc alloc CASES procedural_run header_run)

# Fuzzers (clang only): scripts/test builds them with -DNB_FUZZ=ON and runs
# each for a bounded time.
if(NB_FUZZ)
  add_executable(fuzz_nhdr fuzz/fuzz_nhdr.c)
  target_link_libraries(fuzz_nhdr PRIVATE nimbus)
  target_link_options(fuzz_nhdr PRIVATE -fsanitize=fuzzer)
  add_executable(fuzz_vdb fuzz/fuzz_vdb.c)
  target_link_libraries(fuzz_vdb PRIVATE nimbus)
  target_link_options(fuzz_vdb PRIVATE -fsanitize=fuzzer)
endif()
add_test(NAME data.get_data_fetches_and_checks COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/get_data_test.sh
         ${CMAKE_SOURCE_DIR}/scripts/get-data $<TARGET_FILE:nimbus_cmd> ${NB_DATA_DIR})
set_tests_properties(data.get_data_fetches_and_checks PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300
                     LABELS data)
add_test(NAME sweep.points_trace_and_cost_map COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/sweep_test.sh
         $<TARGET_FILE:nimbus_cmd> $<TARGET_FILE:nimbus-sweep>)
set_tests_properties(sweep.points_trace_and_cost_map PROPERTIES TIMEOUT 300)

if(NB_HAVE_VIEWER)
  add_test(NAME viewer.screenshots_match_render COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/viewer_test.sh
           $<TARGET_FILE:nimbus_cmd>)
  # GLFW and Mesa keep allocations until exit that LeakSanitizer would
  # report as leaks; AddressSanitizer itself stays on.  Label `threads`: the
  # viewer's render thread beside its main thread (ThreadSanitizer's job
  # runs it; tsan.supp names Mesa's own race at exit).
  set_tests_properties(viewer.screenshots_match_render PROPERTIES TIMEOUT 600 LABELS threads
                       ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0;TSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/tsan.supp")
endif()

if(NB_HAVE_MPI)
  add_test(NAME mpi.ranks_make_the_one_process_outputs COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/mpi_test.sh
           $<TARGET_FILE:nimbus_cmd> $<TARGET_FILE:nimbus-mpi> $<TARGET_FILE:nimbus-sweep>)
  # OpenMPI keeps allocations until exit that LeakSanitizer would report as
  # leaks; AddressSanitizer itself stays on.
  set_tests_properties(mpi.ranks_make_the_one_process_outputs PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77
                       ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")
endif()

# The house's rules: each floor includes only the floors below it, and no
# files of a library call each other round (scripts/check-layers).
find_package(Python3 COMPONENTS Interpreter)
if(Python3_FOUND)
  add_test(NAME house.layers_and_circles COMMAND ${Python3_EXECUTABLE}
           ${CMAKE_SOURCE_DIR}/scripts/check-layers ${CMAKE_BINARY_DIR})
endif()

# The house style: every source as .clang-format formats it (skipped without
# Debian 12's clang-format 14).
add_test(NAME house.formatted COMMAND ${CMAKE_SOURCE_DIR}/scripts/check-format)
set_tests_properties(house.formatted PROPERTIES SKIP_RETURN_CODE 77)

# The Python module (python/) against nimbus render, with Debian's python3
# (its python3-numpy; another python3 earlier on PATH may lack NumPy).
# Under the sanitizers the module's library needs their runtimes loaded
# first; Python's own allocations at exit are not nimbus's leaks.
find_program(NB_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NB_PYTHON3)
  add_test(NAME python.module_matches_render COMMAND ${NB_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/python_test.py
           $<TARGET_FILE:nimbus_cmd> ${CMAKE_BINARY_DIR}/python)
  set(_nb_py_env "")
  if(NB_SANITIZE MATCHES "address")
    execute_process(COMMAND ${CMAKE_C_COMPILER} -print-file-name=libasan.so OUTPUT_VARIABLE _nb_asan
                    OUTPUT_STRIP_TRAILING_WHITESPACE)
    execute_process(COMMAND ${CMAKE_C_COMPILER} -print-file-name=libubsan.so OUTPUT_VARIABLE _nb_ubsan
                    OUTPUT_STRIP_TRAILING_WHITESPACE)
    set(_nb_py_env "LD_PRELOAD=${_nb_asan}:${_nb_ubsan};ASAN_OPTIONS=detect_leaks=0")
  elseif(NB_SANITIZE MATCHES "thread")
    execute_process(COMMAND ${CMAKE_C_COMPILER} -print-file-name=libtsan.so OUTPUT_VARIABLE _nb_tsan
                    OUTPUT_STRIP_TRAILING_WHITESPACE)
    set(_nb_py_env "LD_PRELOAD=${_nb_tsan};TSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/tsan.supp")
  endif()
  set_tests_properties(python.module_matches_render PROPERTIES TIMEOUT 300 LABELS threads
                       ENVIRONMENT "${_nb_py_env}")
endif()
