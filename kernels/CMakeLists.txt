# The marching kernels: plain C over plain data (kernel.h), no I/O, no threads.
add_library(nb_kernels STATIC reference.c scalar.c)
target_include_directories(nb_kernels PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(nb_kernels PUBLIC m)
set_target_properties(nb_kernels PROPERTIES POSITION_INDEPENDENT_CODE ON)
