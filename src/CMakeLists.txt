# libnimbus: volumes and their readers, scene, renderer, frames and tiles,
# images.  cli/, app/, viewer/, perf/ and mpi/ are clients of its public
# header (nimbus.h).
add_library(nimbus STATIC alloc.c base.c volume.c readers.c nrrd.c procedural.c scene.c pool.c rayq.c
            renderer.c cache.c bake.c estimate.c frame.c temporal.c resolve.c passes.c image.c output.c png.c exr.c vdb.c)
target_include_directories(nimbus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
find_package(embree 3 REQUIRED)
find_package(PNG REQUIRED)
find_package(OpenEXR 3 CONFIG REQUIRED)
target_link_libraries(nimbus PUBLIC nb_kernels Threads::Threads m ${CMAKE_DL_LIBS} PRIVATE embree PNG::PNG OpenEXR::OpenEXRCore)

# OpenImageIO lives in a module that image.c loads on first use (see image.cpp).
add_library(nb_image_oiio MODULE image.cpp)
set_target_properties(nb_image_oiio PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(nb_image_oiio PRIVATE OpenImageIO::OpenImageIO)
# OpenVDB lives in a module that vdb.c loads on the first VDB file (see
# vdb.cpp); without libopenvdb-dev, nimbus builds and refuses VDB files.
# (Debian's FindOpenVDB.cmake wants Boost's iostreams and a whole Imath
# CMake package; the headers and three libraries are all the module uses.)
find_path(NB_OPENVDB_INCLUDE openvdb/openvdb.h)
find_path(NB_BOOST_INCLUDE boost/numeric/conversion/conversion_traits.hpp)
find_library(NB_OPENVDB_LIB openvdb)
find_library(NB_IMATH_LIB NAMES Imath Imath-3_1)
find_package(TBB CONFIG QUIET)
if(NB_OPENVDB_INCLUDE AND NB_BOOST_INCLUDE AND NB_OPENVDB_LIB AND NB_IMATH_LIB AND TBB_FOUND)
  set(OpenVDB_FOUND TRUE)
  file(STRINGS ${NB_OPENVDB_INCLUDE}/openvdb/version.h _nb_vdb_major REGEX "define OPENVDB_LIBRARY_MAJOR_VERSION_NUMBER")
  string(REGEX MATCH "[0-9]+" OpenVDB_VERSION "${_nb_vdb_major}")
  add_library(nb_vdb MODULE vdb.cpp)
  set_target_properties(nb_vdb PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  target_include_directories(nb_vdb PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_include_directories(nb_vdb SYSTEM PRIVATE ${NB_OPENVDB_INCLUDE} ${NB_BOOST_INCLUDE})
  target_link_libraries(nb_vdb PRIVATE ${NB_OPENVDB_LIB} ${NB_IMATH_LIB} TBB::tbb)
  # The process that reads VDB files for nimbus (vdb_reader.c: OpenVDB's
  # reader is not hardened against damaged files).
  add_executable(nimbus-vdb-reader vdb_reader.c)
  set_target_properties(nimbus-vdb-reader PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  target_include_directories(nimbus-vdb-reader PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(nimbus-vdb-reader PRIVATE ${CMAKE_DL_LIBS})
  target_compile_definitions(nimbus PRIVATE NB_HAVE_VDB=1 NB_VDB_MODULE="$<TARGET_FILE:nb_vdb>"
                             NB_VDB_READER="$<TARGET_FILE:nimbus-vdb-reader>")
  add_dependencies(nimbus nb_vdb nimbus-vdb-reader)
else()
  target_compile_definitions(nimbus PRIVATE NB_HAVE_VDB=0)
  message(STATUS "OpenVDB not found: nimbus will refuse VDB files (apt-get install libopenvdb-dev)")
endif()
# What `nimbus --version` says the library was built with.
set(_nb_built_with "Embree ${embree_VERSION}, libpng ${PNG_VERSION_STRING}, OpenEXR ${OpenEXR_VERSION}")
string(APPEND _nb_built_with ", OpenImageIO ${OpenImageIO_VERSION} (loaded for other image formats and reads)")
if(OpenVDB_FOUND)
  string(APPEND _nb_built_with ", OpenVDB ${OpenVDB_VERSION} (loaded for VDB files)")
endif()
target_compile_definitions(nimbus PRIVATE NB_VERSION="${PROJECT_VERSION}" NB_BUILT_WITH="${_nb_built_with}")
target_compile_definitions(nimbus PRIVATE NB_DATA_DIR="${NB_DATA_DIR}"
                           NB_IMAGE_MODULE="$<TARGET_FILE:nb_image_oiio>")
add_dependencies(nimbus nb_image_oiio)
set_target_properties(nimbus PROPERTIES POSITION_INDEPENDENT_CODE ON) # (python/'s shared library)
