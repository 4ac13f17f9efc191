# The marching kernels: plain C over plain data (kernel.h), no I/O, no
# threads.  march_simd.h is compiled once per ISA, each file with its own
# flags; dispatch.c picks at run time what the CPU can run.

set(_nb_kernel_sources reference.c march_w1.c dispatch.c kscene.c)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|amd64")
  set(NB_HAVE_X86 1)
  list(APPEND _nb_kernel_sources march_avx2.c march_avx512.c)
  set_source_files_properties(march_avx2.c PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  set_source_files_properties(march_avx512.c PROPERTIES COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512vbmi;-mfma")
else()
  set(NB_HAVE_X86 0)
endif()

add_library(nb_kernels STATIC ${_nb_kernel_sources})
target_include_directories(nb_kernels PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(nb_kernels PRIVATE NB_HAVE_X86=${NB_HAVE_X86})
target_link_libraries(nb_kernels PUBLIC m)
set_target_properties(nb_kernels PROPERTIES POSITION_INDEPENDENT_CODE ON)
