# The command-line program: `nimbus render` and the subcommands, with the
# parts perf/ and viewer/ share (option parsing, volume names, reports).
add_library(nb_cli STATIC cli.c report.c volumes.c)
target_include_directories(nb_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(nb_cli PUBLIC NB_VOLUMES_DIR="${NB_VOLUMES_DIR}")
target_link_libraries(nb_cli PUBLIC nimbus)

add_executable(nimbus_cmd main.c)
set_target_properties(nimbus_cmd PROPERTIES OUTPUT_NAME nimbus RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(nimbus_cmd PRIVATE nb_cli)
