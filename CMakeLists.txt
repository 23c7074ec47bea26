cmake_minimum_required(VERSION 3.20)
project(revdmp VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(REVDMP_BUILD_TESTS "Build the unit tests" ON)
option(REVDMP_BUILD_BENCH "Build the Google Benchmark suite" ON)
option(REVDMP_SANITIZE "Build with AddressSanitizer + UBSan" OFF)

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

# --- core: models, learning, fixed-step integration (no solver libraries) ---
file(GLOB REVDMP_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/revdmp/*.cpp)
add_library(revdmp_core STATIC ${REVDMP_CORE_SOURCES})
# The vector kernels must round as the baseline compilation does in their
# AVX2 compilation too (simd.hpp): no contraction into fused multiply-adds.
set_source_files_properties(${CMAKE_SOURCE_DIR}/src/revdmp/simd.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
target_include_directories(revdmp_core PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(revdmp_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json)

# --- I/O: CSV, MAT (matio), model JSON ---
file(GLOB REVDMP_IO_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/io/*.cpp)
add_library(revdmp_io STATIC ${REVDMP_IO_SOURCES})
target_include_directories(revdmp_io PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(revdmp_io PUBLIC revdmp_core PkgConfig::MATIO ZLIB::ZLIB)

# --- solver adapters ---
file(GLOB REVDMP_CVODE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/solvers/cvode/*.cpp)
add_library(revdmp_cvode STATIC ${REVDMP_CVODE_SOURCES})
target_include_directories(revdmp_cvode PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/solvers)
target_link_libraries(revdmp_cvode PUBLIC revdmp_core SUNDIALS::cvode)

# Optional solver adapters: each directory becomes a library when it has
# sources (solvers/ceres: Ceres Solver; solvers/ipopt: Ipopt; solvers/nlopt: NLopt).
set(REVDMP_SOLVER_LIBS)
file(GLOB REVDMP_CERES_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/solvers/ceres/*.cpp)
if(REVDMP_CERES_SOURCES)
  find_package(Ceres REQUIRED)
  add_library(revdmp_ceres STATIC ${REVDMP_CERES_SOURCES})
  target_include_directories(revdmp_ceres PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/solvers)
  target_link_libraries(revdmp_ceres PUBLIC revdmp_core revdmp_cvode Ceres::ceres)
  list(APPEND REVDMP_SOLVER_LIBS revdmp_ceres)
endif()
file(GLOB REVDMP_IPOPT_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/solvers/ipopt/*.cpp)
if(REVDMP_IPOPT_SOURCES)
  pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
  add_library(revdmp_ipopt STATIC ${REVDMP_IPOPT_SOURCES})
  target_include_directories(revdmp_ipopt PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/solvers)
  target_link_libraries(revdmp_ipopt PUBLIC revdmp_core revdmp_cvode PkgConfig::IPOPT)
  list(APPEND REVDMP_SOLVER_LIBS revdmp_ipopt)
endif()
file(GLOB REVDMP_NLOPT_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/solvers/nlopt/*.cpp)
if(REVDMP_NLOPT_SOURCES)
  find_package(NLopt REQUIRED)
  add_library(revdmp_nlopt STATIC ${REVDMP_NLOPT_SOURCES})
  target_include_directories(revdmp_nlopt PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/solvers)
  target_link_libraries(revdmp_nlopt PUBLIC revdmp_core revdmp_cvode NLopt::nlopt)
  list(APPEND REVDMP_SOLVER_LIBS revdmp_nlopt)
endif()

# --- application layer: rollout driver, CLI commands ---
file(GLOB REVDMP_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/app/*.cpp)
add_library(revdmp_app STATIC ${REVDMP_APP_SOURCES})
target_include_directories(revdmp_app PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/solvers)
target_link_libraries(revdmp_app PUBLIC revdmp_core revdmp_io revdmp_cvode ${REVDMP_SOLVER_LIBS})

add_executable(revdmp ${CMAKE_SOURCE_DIR}/src/cli/main.cpp)
target_link_libraries(revdmp PRIVATE revdmp_app)

if(REVDMP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  file(GLOB REVDMP_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/*.cpp)
  add_executable(revdmp_tests ${REVDMP_TEST_SOURCES})
  target_link_libraries(revdmp_tests PRIVATE revdmp_app GTest::gtest GTest::gtest_main)
  target_compile_definitions(revdmp_tests PRIVATE
    REVDMP_CLI_PATH="$<TARGET_FILE:revdmp>"
    REVDMP_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  add_dependencies(revdmp_tests revdmp)
  include(GoogleTest)
  if(REVDMP_SANITIZE)
    set(REVDMP_TEST_TIMEOUT 2400)  # ASan + UBSan at -O1 run several times slower
  else()
    set(REVDMP_TEST_TIMEOUT 600)
  endif()
  gtest_discover_tests(revdmp_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT ${REVDMP_TEST_TIMEOUT})
endif()

if(REVDMP_BUILD_BENCH AND EXISTS ${CMAKE_SOURCE_DIR}/bench/CMakeLists.txt)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  endif()
endif()
