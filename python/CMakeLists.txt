# The Python package revdmp: the compiled module revdmp._revdmp (pybind11)
# and the pure-Python layer in revdmp/ (docs/python.md). Installed with
#   cmake --install build --component python --prefix <site-packages>
# (scripts/setup.sh does it into .venv/).
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.10 CONFIG REQUIRED)

pybind11_add_module(_revdmp MODULE
  src/module.cpp src/convert.cpp src/learn.cpp src/tune.cpp src/experiments.cpp)
target_link_libraries(_revdmp PRIVATE revdmp_all)
target_include_directories(_revdmp PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
# In the build tree the module lands next to a copy of the Python sources,
# so build/python is importable (the tests use the installed package).
set_target_properties(_revdmp PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/revdmp)

file(GLOB REVDMP_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/revdmp/*.py
     ${CMAKE_CURRENT_SOURCE_DIR}/revdmp/*.pyi ${CMAKE_CURRENT_SOURCE_DIR}/revdmp/py.typed)
add_custom_target(revdmp_python_files ALL
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${REVDMP_PY_SOURCES} ${CMAKE_BINARY_DIR}/python/revdmp/
  COMMENT "Python sources -> build/python/revdmp")
add_dependencies(_revdmp revdmp_python_files)

install(TARGETS _revdmp LIBRARY DESTINATION revdmp COMPONENT python EXCLUDE_FROM_ALL)
install(FILES ${REVDMP_PY_SOURCES} DESTINATION revdmp COMPONENT python EXCLUDE_FROM_ALL)
