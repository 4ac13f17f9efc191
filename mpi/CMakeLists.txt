# nimbus-mpi: nimbus render and nimbus-sweep shared among MPI ranks.  Built
# when CMake finds MPI (Debian: libopenmpi-dev); MPI stays out of the library.
find_package(MPI COMPONENTS C QUIET)
if(NOT MPI_C_FOUND)
  message(STATUS "nimbus: no MPI found: no nimbus-mpi (apt-get install libopenmpi-dev openmpi-bin)")
  return()
endif()
message(STATUS "nimbus: nimbus-mpi with MPI ${MPI_C_VERSION}")
add_executable(nimbus-mpi nimbus-mpi.c)
target_link_libraries(nimbus-mpi PRIVATE nb_cli nb_sweep MPI::MPI_C Threads::Threads m)
set_target_properties(nimbus-mpi PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
set(NB_HAVE_MPI ON PARENT_SCOPE)
