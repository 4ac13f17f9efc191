# The `nimbus` program: its subcommands (render, view, convert, info).  The
# top floor: it links the shared command line (cli/) and the viewer.
add_executable(nimbus_cmd main.c volumes.c)
set_target_properties(nimbus_cmd PROPERTIES OUTPUT_NAME nimbus RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(nimbus_cmd PRIVATE nb_cli)
if(NB_HAVE_VIEWER)
  target_link_libraries(nimbus_cmd PRIVATE nb_viewer)
  target_compile_definitions(nimbus_cmd PRIVATE NB_HAVE_VIEWER=1)
endif()
