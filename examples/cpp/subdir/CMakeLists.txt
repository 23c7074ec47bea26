# The C++ example (../stepper/main.cpp) built with revdmp's source tree inside
# this project, without installing it:
#   cmake -S examples/cpp/subdir -B build-subdir && cmake --build build-subdir
# revdmp's tests, benchmarks and install rules stay off in a project that is
# not revdmp itself (REVDMP_BUILD_TESTS, REVDMP_BUILD_BENCH, REVDMP_INSTALL).
cmake_minimum_required(VERSION 3.21)
project(revdmp_subdir_example LANGUAGES CXX)

set(REVDMP_SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../../.. CACHE PATH "revdmp's source tree")
add_subdirectory(${REVDMP_SOURCE_DIR} revdmp)

add_executable(stepper ${CMAKE_CURRENT_SOURCE_DIR}/../stepper/main.cpp)
target_compile_features(stepper PRIVATE cxx_std_17)
target_link_libraries(stepper PRIVATE revdmp::revdmp)
