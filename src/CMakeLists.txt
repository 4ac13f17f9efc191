# libnimbus: volumes and their readers, scene, renderer, frames and tiles,
# images.  app/, viewer/ and perf/ are clients of its public header (nimbus.h).
add_library(nimbus STATIC alloc.c base.c volume.c nrrd.c procedural.c scene.c pool.c rayq.c
            frame.c passes.c image.c output.c png.c exr.c)
target_include_directories(nimbus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
find_package(embree 3 REQUIRED)
find_package(PNG REQUIRED)
find_package(OpenEXR 3 CONFIG REQUIRED)
target_link_libraries(nimbus PUBLIC nb_kernels Threads::Threads m ${CMAKE_DL_LIBS} PRIVATE embree PNG::PNG OpenEXR::OpenEXRCore)

# OpenImageIO lives in a module that image.c loads on first use (see image.cpp).
add_library(nb_image_oiio MODULE image.cpp)
set_target_properties(nb_image_oiio PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(nb_image_oiio PRIVATE OpenImageIO::OpenImageIO)
# What `nimbus --version` says the library was built with.
set(_nb_built_with "Embree ${embree_VERSION}, libpng ${PNG_VERSION_STRING}, OpenEXR ${OpenEXR_VERSION}")
if(NB_SLEEF_VERSION)
  string(APPEND _nb_built_with ", ${NB_SLEEF_VERSION}")
endif()
string(APPEND _nb_built_with ", OpenImageIO ${OpenImageIO_VERSION} (loaded for other image formats and reads)")
target_compile_definitions(nimbus PRIVATE NB_VERSION="${PROJECT_VERSION}" NB_BUILT_WITH="${_nb_built_with}")
target_compile_definitions(nimbus PRIVATE NB_DATA_DIR="${NB_DATA_DIR}"
                           NB_IMAGE_MODULE="$<TARGET_FILE:nb_image_oiio>")
add_dependencies(nimbus nb_image_oiio)
