# The command line's shared parts (no state of their own): render's options,
# the numbers and lists options take, a loaded volume's framing,
# a whole render run, reports.  The programs of app/, viewer/, perf/ and
# mpi/ link them; they use only the library's public header.
add_library(nb_cli STATIC options.c numbers.c framing.c run.c report.c)
target_include_directories(nb_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(nb_cli PUBLIC NB_VOLUMES_DIR="${NB_VOLUMES_DIR}")
target_link_libraries(nb_cli PUBLIC nimbus)
set_target_properties(nb_cli PROPERTIES POSITION_INDEPENDENT_CODE ON) # (python/'s shared library)
