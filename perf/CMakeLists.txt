# Benchmarks: programs that print tables (see README, "Performance").
add_executable(nimbus-frames frames.c orbit.c)
target_link_libraries(nimbus-frames PRIVATE nb_cli)
set_target_properties(nimbus-frames PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# The sweep is a library too: nimbus-mpi (mpi/) shares its points among ranks.
add_library(nb_sweep STATIC sweep.c)
target_include_directories(nb_sweep PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(nb_sweep PUBLIC nb_cli m)

add_executable(nimbus-sweep sweep_main.c)
target_link_libraries(nimbus-sweep PRIVATE nb_sweep)
set_target_properties(nimbus-sweep PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
set_target_properties(nb_sweep PROPERTIES POSITION_INDEPENDENT_CODE ON) # (python/'s shared library)

add_executable(nimbus-exp-error exp_error.c)
target_link_libraries(nimbus-exp-error PRIVATE nb_kernels m)
set_target_properties(nimbus-exp-error PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|amd64") # (x86 gathers and loads)
  add_executable(nimbus-loads loads.c)
  set_target_properties(nimbus-loads PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
endif()
