# The Python module nimbus (python/nimbus/__init__.py, over ctypes) and its
# C side, libnimbus_py.so (nimbus_py.c): both into build/python/nimbus, so
# that PYTHONPATH=build/python imports it.  Needs NumPy only to import.
add_library(nimbus_py SHARED nimbus_py.c)
target_link_libraries(nimbus_py PRIVATE nb_sweep nb_cli)
set_target_properties(nimbus_py PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/nimbus
                      C_VISIBILITY_PRESET hidden)
configure_file(nimbus/__init__.py ${CMAKE_BINARY_DIR}/python/nimbus/__init__.py COPYONLY)
