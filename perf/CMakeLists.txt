# Benchmarks: programs that print tables (see README, "Performance").
add_executable(nimbus-frames frames.c)
target_link_libraries(nimbus-frames PRIVATE nb_cli)
set_target_properties(nimbus-frames PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

add_executable(nimbus-sweep sweep.c)
target_link_libraries(nimbus-sweep PRIVATE nb_cli m)
set_target_properties(nimbus-sweep PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
