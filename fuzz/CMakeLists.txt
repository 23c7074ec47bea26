# libFuzzer targets for revdmp's parsers. A separate CMake project (it needs
# clang and instruments the project's sources itself); scripts/fuzz.sh
# configures and runs it:
#
#   CC=clang CXX=clang++ cmake -S fuzz -B build-fuzz && cmake --build build-fuzz -j2
#
# Targets: fuzz_csv, fuzz_mat, fuzz_model_json, fuzz_speed_schedule,
# fuzz_experiment_config (see
# fuzz_checks.hpp), and the seed generators gen_mat_seeds, gen_model_seeds.
cmake_minimum_required(VERSION 3.20)
project(revdmp_fuzz VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "The fuzz targets need clang (libFuzzer): configure with CXX=clang++ "
                      "(found ${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER})")
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  # No NDEBUG: Eigen's and libstdc++'s assertions stay on and are findings too.
  set(CMAKE_BUILD_TYPE FuzzDebug CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_FUZZDEBUG "-O1 -g")
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

get_filename_component(REVDMP_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/.. ABSOLUTE)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(SUNDIALS REQUIRED COMPONENTS cvode)
find_package(nlohmann_json 3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)
find_package(ZLIB REQUIRED)
find_package(Ceres REQUIRED)

set(REVDMP_SAN_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)

# The project's sources, instrumented for coverage (fuzzer-no-link) and
# sanitizers: the model core, the I/O parsers, and the rollout driver (for
# SpeedSchedule) with the CVODE adapter it references, and the experiment
# config parser (toml++, header-only).
file(GLOB REVDMP_FUZZ_SOURCES CONFIGURE_DEPENDS
     ${REVDMP_ROOT}/src/revdmp/*.cpp
     ${REVDMP_ROOT}/src/revdmp/io/*.cpp
     ${REVDMP_ROOT}/src/revdmp/models/*.cpp)
list(APPEND REVDMP_FUZZ_SOURCES ${REVDMP_ROOT}/solvers/revdmp/solvers/cvode_integrator.cpp
     ${REVDMP_ROOT}/solvers/revdmp/solvers/ceres_fit.cpp ${REVDMP_ROOT}/solvers/revdmp/solvers/ceres_fit_costs.cpp
     ${REVDMP_ROOT}/src/revdmp/workflow/rollout.cpp
     ${REVDMP_ROOT}/experiments/revdmp/experiments/experiment_config.cpp)
add_library(revdmp_fuzz_lib STATIC ${REVDMP_FUZZ_SOURCES})
target_include_directories(revdmp_fuzz_lib PUBLIC ${REVDMP_ROOT}/src ${REVDMP_ROOT}/solvers ${REVDMP_ROOT}/experiments)
target_compile_options(revdmp_fuzz_lib PUBLIC ${REVDMP_SAN_FLAGS} PRIVATE -fsanitize=fuzzer-no-link)
target_compile_definitions(revdmp_fuzz_lib PUBLIC _GLIBCXX_ASSERTIONS)
target_link_options(revdmp_fuzz_lib PUBLIC -fsanitize=address,undefined)
target_link_libraries(revdmp_fuzz_lib PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
                                             PkgConfig::MATIO ZLIB::ZLIB SUNDIALS::cvode Ceres::ceres)

foreach(target csv mat model_json speed_schedule experiment_config)
  add_executable(fuzz_${target} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_${target}.cpp)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(fuzz_${target} PRIVATE revdmp_fuzz_lib)
endforeach()

# Seed generators (plain programs; sanitized like the library they link).
add_executable(gen_model_seeds ${CMAKE_CURRENT_SOURCE_DIR}/gen_model_seeds.cpp)
target_link_libraries(gen_model_seeds PRIVATE revdmp_fuzz_lib)
add_executable(gen_mat_seeds ${CMAKE_CURRENT_SOURCE_DIR}/gen_mat_seeds.cpp)
target_link_libraries(gen_mat_seeds PRIVATE PkgConfig::MATIO)
