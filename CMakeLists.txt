cmake_minimum_required(VERSION 3.20)
project(nimbus VERSION 0.1 LANGUAGES C CXX)

# nimbus: a SIMD, multithreaded CPU volume renderer.  C17 everywhere; the only
# C++ is the two shims behind C interfaces, each a module loaded on first use:
# OpenImageIO's (src/image.cpp, behind src/image.h) and OpenVDB's
# (src/vdb.cpp, behind src/vdb.h).

set(CMAKE_C_STANDARD 17)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

set(NB_SANITIZE "" CACHE STRING "Sanitizers to build with: address,undefined or thread")
option(NB_FUZZ "Build the libFuzzer targets (needs clang)" OFF)

add_compile_options(-Wall -Wextra -Werror -Wshadow -Wno-unused-parameter)
# sqrt and the like need not set errno (nothing reads it after them): they
# become single instructions, and loops over them can be vectorised
add_compile_options(-fno-math-errno)
if(NB_SANITIZE)
  add_compile_options(-fsanitize=${NB_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${NB_SANITIZE})
endif()
if(NB_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

find_package(Threads REQUIRED)
find_package(OpenImageIO REQUIRED)
# OpenImageIO's imported target names include directories (OpenCV's) that
# Debian does not install; CMake's generate step fails on a missing one.
get_target_property(_oiio_inc OpenImageIO::OpenImageIO INTERFACE_INCLUDE_DIRECTORIES)
set(_oiio_inc_ok "")
foreach(_d IN LISTS _oiio_inc)
  if(EXISTS "${_d}")
    list(APPEND _oiio_inc_ok "${_d}")
  endif()
endforeach()
set_target_properties(OpenImageIO::OpenImageIO PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_oiio_inc_ok}")

# Where the practice's data and the project's headers are looked for by default.
get_filename_component(_nb_shared_volumes "${CMAKE_SOURCE_DIR}/../shared/volumes" ABSOLUTE)
set(NB_DATA_DIR "${_nb_shared_volumes}" CACHE PATH "Directory with the practice's .data files")
set(NB_VOLUMES_DIR "${CMAKE_SOURCE_DIR}/volumes")

# Floors, lowest first: each includes only the ones below it.
add_subdirectory(kernels)
add_subdirectory(src)
add_subdirectory(cli)
add_subdirectory(viewer)
add_subdirectory(app)

add_subdirectory(perf)
add_subdirectory(mpi)
add_subdirectory(python)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
