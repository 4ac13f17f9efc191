# libnimbus: volumes, scene, frames and tiles, images.  The command line is
# a client of the library's public header (nimbus.h), like viewer/ and perf/.
add_library(nimbus STATIC alloc.c volume.c procedural.c scene.c pool.c rayq.c frame.c image.c)
target_include_directories(nimbus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
find_package(embree 3 REQUIRED)
target_link_libraries(nimbus PUBLIC nb_kernels Threads::Threads m ${CMAKE_DL_LIBS} PRIVATE embree)

# OpenImageIO lives in a module that image.c loads on first use (see image.cpp).
add_library(nb_image_oiio MODULE image.cpp)
set_target_properties(nb_image_oiio PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(nb_image_oiio PRIVATE OpenImageIO::OpenImageIO)
target_compile_definitions(nimbus PRIVATE NB_DATA_DIR="${NB_DATA_DIR}"
                           NB_IMAGE_MODULE="$<TARGET_FILE:nb_image_oiio>")
add_dependencies(nimbus nb_image_oiio)

add_library(nb_cli STATIC cli.c report.c)
target_compile_definitions(nb_cli PUBLIC NB_VOLUMES_DIR="${NB_VOLUMES_DIR}")
target_link_libraries(nb_cli PUBLIC nimbus)

add_executable(nimbus_cmd main.c)
set_target_properties(nimbus_cmd PROPERTIES OUTPUT_NAME nimbus RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(nimbus_cmd PRIVATE nb_cli)
