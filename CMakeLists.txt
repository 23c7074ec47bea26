cmake_minimum_required(VERSION 3.21)
project(revdmp VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# Built inside another project (add_subdirectory), revdmp leaves the build
# type, the output directories and installation to that project, and builds
# neither its tests nor its benchmarks unless asked to.
if(PROJECT_IS_TOP_LEVEL)
  if(NOT CMAKE_BUILD_TYPE)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  endif()
  set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()

option(REVDMP_BUILD_TESTS "Build the unit tests" ${PROJECT_IS_TOP_LEVEL})
option(REVDMP_BUILD_BENCH "Build the Google Benchmark suite" ${PROJECT_IS_TOP_LEVEL})
option(REVDMP_SANITIZE "Build with AddressSanitizer + UBSan" OFF)
option(REVDMP_INSTALL "Generate the install rules and revdmpConfig.cmake" ${PROJECT_IS_TOP_LEVEL})
# The Python package (python/, docs/python.md): on by default when top level
# and pybind11 is installed. The interpreter is Debian's /usr/bin/python3
# (its numpy, matplotlib, pandas) unless -DPython_EXECUTABLE=... says otherwise.
if(PROJECT_IS_TOP_LEVEL)
  if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter of the revdmp package")
  endif()
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 2.10 CONFIG QUIET)
endif()
if(PROJECT_IS_TOP_LEVEL AND pybind11_FOUND)
  set(REVDMP_PYTHON_DEFAULT ON)
else()
  set(REVDMP_PYTHON_DEFAULT OFF)
endif()
option(REVDMP_BUILD_PYTHON "Build the Python package revdmp (pybind11)" ${REVDMP_PYTHON_DEFAULT})

if(REVDMP_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  # Eigen assumes glibc's malloc is 16-byte aligned except under ASan, where
  # it switches to its own aligned allocator (an offset byte before each
  # block). The system's Ceres is built without ASan and allocates Eigen
  # matrices that our code frees (ceres::GradientChecker's results): with two
  # allocators that is a heap-buffer-overflow in Eigen's free. Keep the
  # system's ABI; ASan's malloc is 16-byte aligned, and Eigen's alignment
  # assertion (on in the sanitizer build) would catch it if it were not.
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
  add_link_options(-fsanitize=address,undefined)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(SUNDIALS REQUIRED COMPONENTS cvode)
find_package(nlohmann_json 3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)
find_package(ZLIB REQUIRED)  # src/io/mat_check.cpp inflates compressed MAT variables

set(REVDMP_SRC ${CMAKE_CURRENT_SOURCE_DIR}/src/revdmp)
set(REVDMP_SOLVERS ${CMAKE_CURRENT_SOURCE_DIR}/solvers/revdmp/solvers)
set(REVDMP_EXPERIMENTS ${CMAKE_CURRENT_SOURCE_DIR}/experiments/revdmp/experiments)
set(REVDMP_LIBRARIES)

# revdmp_add_library(NAME INCLUDE_ROOT SOURCES... LINK deps...): one part of
# the library; headers are included as <revdmp/...> from INCLUDE_ROOT in the
# build tree and from include/ once installed.
function(revdmp_add_library name root)
  cmake_parse_arguments(ARG "" "" "SOURCES;LINK" ${ARGN})
  add_library(${name} STATIC ${ARG_SOURCES})
  add_library(revdmp::${name} ALIAS ${name})
  string(REGEX REPLACE "^revdmp_" "" export_name ${name})
  set_target_properties(${name} PROPERTIES EXPORT_NAME ${export_name} POSITION_INDEPENDENT_CODE ON)
  target_include_directories(${name} PUBLIC $<BUILD_INTERFACE:${root}> $<INSTALL_INTERFACE:include>)
  target_link_libraries(${name} PUBLIC ${ARG_LINK})
  set(REVDMP_LIBRARIES ${REVDMP_LIBRARIES} ${name} PARENT_SCOPE)
endfunction()

# --- core: models, learning, fixed-step integration (no solver libraries) ---
file(GLOB REVDMP_CORE_SOURCES CONFIGURE_DEPENDS ${REVDMP_SRC}/*.cpp)
revdmp_add_library(revdmp_core ${CMAKE_CURRENT_SOURCE_DIR}/src SOURCES ${REVDMP_CORE_SOURCES}
                   LINK Eigen3::Eigen nlohmann_json::nlohmann_json)
# The vector kernels must round as the baseline compilation does in their
# AVX2 compilation too (simd.hpp): no contraction into fused multiply-adds.
set_source_files_properties(${REVDMP_SRC}/simd.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")

# --- I/O: CSV, MAT (matio), model JSON ---
file(GLOB REVDMP_IO_SOURCES CONFIGURE_DEPENDS ${REVDMP_SRC}/io/*.cpp)
revdmp_add_library(revdmp_io ${CMAKE_CURRENT_SOURCE_DIR}/src SOURCES ${REVDMP_IO_SOURCES}
                   LINK revdmp_core PkgConfig::MATIO ZLIB::ZLIB)

# --- solver adapters (solvers/revdmp/solvers) ---
find_package(Ceres REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
find_package(NLopt REQUIRED)
set(REVDMP_SOLVERS_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/solvers)
revdmp_add_library(revdmp_cvode ${REVDMP_SOLVERS_ROOT} SOURCES ${REVDMP_SOLVERS}/cvode_integrator.cpp
                   LINK revdmp_core SUNDIALS::cvode)
revdmp_add_library(revdmp_ceres ${REVDMP_SOLVERS_ROOT}
                   SOURCES ${REVDMP_SOLVERS}/ceres_fit.cpp ${REVDMP_SOLVERS}/ceres_fit_costs.cpp
                   LINK revdmp_core revdmp_cvode Ceres::ceres)
# The gain-tuning program (solved by the Ipopt and the NLopt adapter).
revdmp_add_library(revdmp_gain_problem ${REVDMP_SOLVERS_ROOT} SOURCES ${REVDMP_SOLVERS}/gain_problem.cpp
                   LINK revdmp_core revdmp_cvode Ceres::ceres)
revdmp_add_library(revdmp_ipopt ${REVDMP_SOLVERS_ROOT} SOURCES ${REVDMP_SOLVERS}/ipopt_gain_solver.cpp ${REVDMP_SOLVERS}/ipopt_profile.cpp ${REVDMP_SOLVERS}/jerk_profile.cpp
                   ${REVDMP_SOLVERS}/ipopt_lock.cpp
                   LINK revdmp_gain_problem PkgConfig::IPOPT)
revdmp_add_library(revdmp_nlopt ${REVDMP_SOLVERS_ROOT} SOURCES ${REVDMP_SOLVERS}/nlopt_gain_solver.cpp
                   LINK revdmp_gain_problem NLopt::nlopt)

# --- model descriptors and registry, model files (src/revdmp/models) ---
file(GLOB REVDMP_MODELS_SOURCES CONFIGURE_DEPENDS ${REVDMP_SRC}/models/*.cpp)
revdmp_add_library(revdmp_models ${CMAKE_CURRENT_SOURCE_DIR}/src SOURCES ${REVDMP_MODELS_SOURCES}
                   LINK revdmp_core revdmp_io revdmp_ceres)

# --- workflows: demonstration preparation, rollouts, metrics, tuning ---
file(GLOB REVDMP_WORKFLOW_SOURCES CONFIGURE_DEPENDS ${REVDMP_SRC}/workflow/*.cpp)
revdmp_add_library(revdmp_workflow ${CMAKE_CURRENT_SOURCE_DIR}/src SOURCES ${REVDMP_WORKFLOW_SOURCES}
                   LINK revdmp_core revdmp_io revdmp_models revdmp_cvode revdmp_ceres revdmp_ipopt revdmp_nlopt)

# --- experiments: drivers, sweeps, simulations (experiments/revdmp/experiments) ---
file(GLOB REVDMP_EXPERIMENT_SOURCES CONFIGURE_DEPENDS ${REVDMP_EXPERIMENTS}/*.cpp)
revdmp_add_library(revdmp_experiments ${CMAKE_CURRENT_SOURCE_DIR}/experiments
                   SOURCES ${REVDMP_EXPERIMENT_SOURCES} LINK revdmp_workflow)
# The source tree the provenance records (git commit, dirty): from CMake, not __FILE__, which ccache's
# base_dir makes relative.
target_compile_definitions(revdmp_experiments PRIVATE REVDMP_SOURCE_TREE="${CMAKE_CURRENT_SOURCE_DIR}")
# MuJoCo (libmujoco-dev 2.2.2): the peg-in-hole of mujoco_sim.cpp; headless, the C API only.
find_package(mujoco 2.2 REQUIRED)
target_link_libraries(revdmp_experiments PUBLIC mujoco::mujoco)

# revdmp::revdmp: the whole library.
add_library(revdmp_all INTERFACE)
add_library(revdmp::revdmp ALIAS revdmp_all)
set_target_properties(revdmp_all PROPERTIES EXPORT_NAME revdmp)
target_link_libraries(revdmp_all INTERFACE revdmp_experiments)
list(APPEND REVDMP_LIBRARIES revdmp_all)

# --- the command line (cli/): flags and messages only ---
file(GLOB REVDMP_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp)
list(REMOVE_ITEM REVDMP_CLI_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/cli/main.cpp)
add_library(revdmp_cli STATIC ${REVDMP_CLI_SOURCES})
target_include_directories(revdmp_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cli)
target_link_libraries(revdmp_cli PUBLIC revdmp_all)
add_executable(revdmp ${CMAKE_CURRENT_SOURCE_DIR}/cli/main.cpp)
target_link_libraries(revdmp PRIVATE revdmp_cli)

# --- installation: headers, libraries, the CLI, revdmpConfig.cmake ---
# scripts/test_install.sh builds examples/cpp/ against an installed copy.
if(REVDMP_INSTALL)
  include(GNUInstallDirs)
  include(CMakePackageConfigHelpers)
  install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/src/revdmp ${CMAKE_CURRENT_SOURCE_DIR}/solvers/revdmp
                    ${CMAKE_CURRENT_SOURCE_DIR}/experiments/revdmp
          DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.hpp")
  install(TARGETS ${REVDMP_LIBRARIES} EXPORT revdmpTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
  install(TARGETS revdmp RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  set(REVDMP_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/revdmp)
  install(EXPORT revdmpTargets NAMESPACE revdmp:: DESTINATION ${REVDMP_CMAKE_DIR})
  configure_package_config_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/revdmpConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/revdmpConfig.cmake INSTALL_DESTINATION ${REVDMP_CMAKE_DIR})
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/revdmpConfigVersion.cmake
    COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/revdmpConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/revdmpConfigVersion.cmake
          DESTINATION ${REVDMP_CMAKE_DIR})
endif()

if(REVDMP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  file(GLOB REVDMP_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*.cpp)
  add_executable(revdmp_tests ${REVDMP_TEST_SOURCES})
  target_link_libraries(revdmp_tests PRIVATE revdmp_cli GTest::gtest GTest::gtest_main)
  target_compile_definitions(revdmp_tests PRIVATE
    REVDMP_CLI_PATH="$<TARGET_FILE:revdmp>"
    REVDMP_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
  add_dependencies(revdmp_tests revdmp)
  include(GoogleTest)
  if(REVDMP_SANITIZE)
    set(REVDMP_TEST_TIMEOUT 2400)  # ASan + UBSan at -O1 run several times slower
  else()
    set(REVDMP_TEST_TIMEOUT 600)
  endif()
  gtest_discover_tests(revdmp_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT ${REVDMP_TEST_TIMEOUT})
  add_subdirectory(tests/compile_fail)  # code that must not compile (dangling systems)
endif()

if(REVDMP_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(REVDMP_BUILD_BENCH AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  endif()
endif()
